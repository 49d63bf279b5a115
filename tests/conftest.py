"""Shared fixtures: the component FMUs are built once per test session."""
from __future__ import annotations

import pytest

from quadload import build, paths


@pytest.fixture(scope="session")
def fmu_paths():
    """``{model name: path}`` of freshly built (or current) component FMUs."""
    return build.build_fmus(paths.fmu_dir())
