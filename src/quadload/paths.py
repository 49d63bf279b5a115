"""Where quadload finds its sources and puts what it builds.

quadload runs from a source checkout (``pip install -e .``): the FMUs are built
into ``<checkout>/fmus`` and the system structures are read from
``<checkout>/ssp``. ``QUADLOAD_HOME`` points elsewhere.
"""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def project_root() -> Path:
    home = os.environ.get("QUADLOAD_HOME")
    if home:
        return Path(home).resolve()
    return PACKAGE_DIR.parents[1]


def fmu_dir() -> Path:
    """Built FMUs (``fmus/``)."""
    return project_root() / "fmus"


def ssp_source_dir() -> Path:
    """System-structure sources and parameter sets (``ssp/``)."""
    return project_root() / "ssp"
