"""``python -m quadload`` is the ``quadload`` command (for a Python whose
scripts folder is not on PATH): same output, same exit codes."""
from __future__ import annotations

import subprocess
import sys

from quadload import __version__


def _module(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadload", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_python_m_quadload_runs_the_command(tmp_path):
    done = _module("--version", cwd=tmp_path)
    assert (done.returncode, done.stdout.strip()) == (0, f"quadload {__version__}")
    info = _module("info", "smc_step", cwd=tmp_path)
    assert info.returncode == 0 and info.stdout.startswith("system smc_step ")


def test_python_m_quadload_keeps_the_exit_codes_of_bad_input(tmp_path):
    done = _module("run", "nope.ssp", cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith("quadload: error: nope.ssp: no such file")
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
