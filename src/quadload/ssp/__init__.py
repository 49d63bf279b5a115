"""SSP 1.0 system structures: safe archive extraction, reading (schema-checked)
into ``quadload.ssp.model``, and writing archives other tools open."""
