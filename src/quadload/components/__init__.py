"""The FMU slave classes, one per module. Each module is an FMU entry script
with a unique module name (``quadload_<part>``): pythonfmu FMUs whose scripts
share a module name cannot be loaded in one process."""

#: FMU model name -> entry-script module of this package.
ENTRY_SCRIPTS = {
    "QuadrotorPendulum": "quadload_plant",
    "AltitudeFL": "quadload_altitude",
    "AttitudeFL": "quadload_attitude",
    "HorizontalSMC": "quadload_smc",
    "HorizontalPFLC": "quadload_pflc",
    "HorizontalPD": "quadload_pd",
    "InputShaper": "quadload_shaper",
    "Reference": "quadload_reference",
}
