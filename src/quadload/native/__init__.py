"""Native (C) FMUs: components that did not come from quadload's Python code.

``HorizontalSMC_C`` is the sliding mode controller of MODEL.md §2 written in C
against the FMI 2 headers FMPy ships and compiled with gcc. Its interface is
generated from the same variable table as the Python FMU ``HorizontalSMC``
(``quadload.components.quadload_smc.VARIABLES``), so an SSD can swap one for
the other without any other change. Build it with::

    from quadload.native.build import build_native_smc
    build_native_smc()            # -> <checkout>/fmus/HorizontalSMC_C.fmu

or ``python -m quadload.native.build [--force] [DEST]``.
"""

#: modelIdentifier and modelName of the C sliding mode controller FMU.
MODEL_IDENTIFIER = "HorizontalSMC_C"
