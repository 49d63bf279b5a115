"""Every command that writes files, run from another working directory with
relative names: the output paths are made absolute before any work (a
command may change directory -- the container export works in a temporary
folder -- or start processes), and each "wrote X" (on stderr) names a file
that is there, with the content the command promises."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import quadload
from quadload.cli import main

ROOT = Path(__file__).resolve().parents[1]
STOP = 0.1


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """A working directory that is neither the project nor the test's folder."""
    work = tmp_path / "somewhere" / "else"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    return work


def announced(capsys, argv) -> list:
    """Run ``quadload ARGV`` (exit 0, nothing on stdout); the files its
    "wrote" lines name, each checked to exist."""
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert out == "" or argv[0] in ("run", "check"), out
    files = [Path(line.split(" ")[1]) for line in err.splitlines() if line.startswith("wrote ")]
    assert files and all(f.is_absolute() and f.is_file() for f in files), err
    return files


def test_run_writes_its_three_outputs_where_it_was_asked(capsys, fmu_paths, elsewhere):
    files = announced(capsys, ["run", "smc_step", "--stop-time", str(STOP), "--no-progress",
                               "-o", "out/r.csv", "--metrics-json", "out/m", "--plot", "out/p.png"])
    out = elsewhere / "out"
    assert files == [out / "r.csv", out / "m.json", out / "p.png"]
    assert sorted(p.name for p in out.iterdir()) == ["m.json", "p.png", "r.csv", "r.csv.json"]
    expected = quadload.simulate("smc_step", stop_time=STOP)
    written = quadload.read_result(out / "r.csv")
    assert all(np.array_equal(written[n], expected[n]) for n in expected.dtype.names)
    assert json.loads((out / "m.json").read_text()) == quadload.metrics(expected)
    with Image.open(out / "p.png") as png:
        assert png.format == "PNG" and png.size[0] > 100


@pytest.mark.slow
def test_export_writes_the_fmu_and_the_archive_where_it_was_asked(capsys, fmu_paths, elsewhere):
    """The container FMU (its export works in a temporary folder: the relative
    name used to land there and vanish) and the baked archive."""
    from fmpy import simulate_fmu
    fmu, = announced(capsys, ["export", "smc_step", "exports/smc_step.fmu", "--stop-time", "0.1"])
    assert fmu == elsewhere / "exports" / "smc_step.fmu"
    result = simulate_fmu(str(fmu), stop_time=0.1)
    reference = quadload.simulate("smc_step", stop_time=0.1)
    np.testing.assert_array_equal(result["plant.x"], reference["plant.x"])  # bitwise, as run
    archive, = announced(capsys, ["export", "smc_step", "exports/l2.ssp", "--parameter-set", "l2"])
    assert archive == elsewhere / "exports" / "l2.ssp"
    assert quadload.parameters("exports/l2.ssp")["plant.l"] == 2.0


@pytest.mark.slow
def test_animate_writes_where_it_was_asked(capsys, fmu_paths, elsewhere):
    announced(capsys, ["run", "smc_step", "--stop-time", "1", "--output-interval", "0.01",
                       "--no-progress", "-o", "runs/r.csv"])
    gif, = announced(capsys, ["animate", "runs/r.csv", "-o", "films/r.gif", "--fps", "5",
                              "--dpi", "40", "--no-progress"])
    assert gif == elsewhere / "films" / "r.gif"
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 6


def test_sweep_writes_where_it_was_asked(capsys, fmu_paths, elsewhere):
    (elsewhere / "specs").mkdir()
    (elsewhere / "specs" / "tiny.yaml").write_text(
        "name: tiny\ncontrollers:\n  smc: smc_step\ngrid:\n  l: [0.5, 1.0]\n"
        "targets:\n  l: [plant.l]\nmetrics: [max_abs_alpha]\nstop_time: 0.2\n")
    results, = announced(capsys, ["sweep", "specs/tiny.yaml", "--workers", "0", "--no-progress",
                                  "--out", "results/tiny.csv"])
    assert results == elsewhere / "results" / "tiny.csv"
    rows = results.read_text().splitlines()
    assert len(rows) == 3 and "max_abs_alpha" in rows[0]


@pytest.mark.slow
def test_paper_writes_where_it_was_asked(capsys, fmu_paths, elsewhere):
    """The paper's runs go to worker processes: --out is resolved before they start
    (a coarse step, to keep it short)."""
    assert main(["paper", "--out", "rel/paper", "--step", "0.01", "--no-progress"]) in (0, 1)
    out, err = capsys.readouterr()
    assert out == ""
    line = next(line for line in err.splitlines() if line.startswith("wrote "))
    paper = elsewhere / "rel" / "paper"
    assert line.startswith(f"wrote {paper / 'report.md'}, {paper / 'results.json'} and ")
    assert (paper / "report.md").read_text().startswith("#")
    assert json.loads((paper / "results.json").read_text())["claims"]


@pytest.mark.slow
def test_build_from_another_directory_builds_into_the_project(capsys, fmu_paths, elsewhere):
    """``quadload build`` writes into the project (fmus/, ssp/), not into the
    working directory; every path it names is there."""
    assert main(["build"]) == 0
    out, err = capsys.readouterr()
    assert out == ""
    named = [Path(line.rsplit(": ", 1)[1]) for line in err.splitlines() if ": /" in line]
    assert named and all(p.exists() for p in named), err
    assert list(elsewhere.iterdir()) == []


def test_vectors_and_check_write_where_they_were_asked(capsys, fmu_paths, elsewhere):
    """``quadload vectors -o DIR`` and ``quadload check --json FILE``: the
    announced folder holds the Cross-Check files, the report is the run's."""
    assert main(["vectors", "HorizontalPD", "-o", "vec"]) == 0
    err = capsys.readouterr().err
    assert err.strip() == f"wrote {elsewhere / 'vec' / 'HorizontalPD'}"
    folder = elsewhere / "vec" / "HorizontalPD"
    assert sorted(p.name for p in folder.iterdir()) == [
        "HorizontalPD_in.csv", "HorizontalPD_ref.csv", "HorizontalPD_ref.opt", "ReadMe.md"]
    report, = announced(capsys, ["check", str(fmu_paths["HorizontalPD"]), "--vectors",
                                 "vec/HorizontalPD", "--json", "reports/pd.json"])
    assert report == elsewhere / "reports" / "pd.json"
    assert json.loads(report.read_text())["result"] == "pass"
