"""Integration tier: the package as a user installs it, from a wheel, in a fresh venv.

The wheel is built from this checkout and installed (not editable) into a new
virtual environment, first bare: ``import quad_fmu`` works with numpy and scipy
alone and imports nothing of FMI, plotting or progress bars, and ``quad-fmu
build`` says which extra it needs; then with the ``fmi`` and ``plot`` extras:
from an empty folder ``quad-fmu build`` and ``quad-fmu simulate`` work, the
slave sources travel as package data, and no top-level ``bench`` or
``fmu_src`` is installed.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]


def run(args, cwd, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # From a copy of the sources: setuptools builds in the source tree, and a build/
    # left there (where the FMUs also go) must neither be written nor packaged.
    source = out / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "out", "*.egg-info", "__pycache__", ".pytest_cache",
        ".hypothesis"))
    proc = run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                "--disable-pip-version-check", "-w", out, source], cwd=out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (path,) = out.glob("quad_fmu-*.whl")
    return path


def test_wheel_holds_the_packages_and_the_slave_sources_only(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"quad_fmu"}, tops
    for slave in ("quadrotor_plant.py", "rhc_controller.py", "slave_base.py", "variables.py",
                  "pythonfmu_workarounds.py"):
        assert f"quad_fmu/fmi/slaves/{slave}" in names, slave
    for source in ("model.c", "linalg.c", "fmi2Functions.c", "model.h", "linalg.h",
                   "fmi2/fmi2Functions.h"):
        assert f"quad_fmu/fmi/slaves/native/{source}" in names, source


def test_installed_wheel_imports_bare_then_builds_and_simulates_from_an_empty_folder(
        wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    cli = env_dir / "bin" / "quad-fmu"
    pip = [python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    empty = tmp_path / "empty"
    empty.mkdir()

    proc = run([*pip, wheel], cwd=empty)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # The library alone: numpy and scipy, nothing of FMI, plotting or progress bars.
    probe = ("import json, sys, quad_fmu; from quad_fmu import scenarios, simulate; "
             "r = scenarios.scenario('hover').with_overrides(stop=0.5).simulate(); "
             "print(json.dumps({'file': quad_fmu.__file__, 'rows': len(r), 'modules': "
             "sorted({m.split('.')[0] for m in sys.modules})}))")
    proc = run([python, "-c", probe], cwd=empty)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout)
    assert str(env_dir) in info["file"], "imported from the checkout, not the wheel"
    assert info["rows"] == 51
    assert not {"fmpy", "pythonfmu", "matplotlib", "tqdm"} & set(info["modules"])
    proc = run([python, "-c", "import bench"], cwd=empty)
    assert proc.returncode != 0 and "No module named 'bench'" in proc.stderr
    proc = run([python, "-c", "import fmu_src"], cwd=empty)
    assert proc.returncode != 0 and "No module named 'fmu_src'" in proc.stderr
    proc = run([cli, "build", "--out", tmp_path / "fmus"], cwd=empty)
    assert proc.returncode == 2
    assert "pip install 'quad-fmu[fmi]'" in proc.stderr, proc.stderr
    proc = run([cli, "list"], cwd=empty)            # needs the library only
    assert proc.returncode == 0 and "vcca2015-fig3" in proc.stdout, proc.stderr

    proc = run([*pip, f"{wheel}[fmi,plot]"], cwd=empty)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = run([cli, "build", "--out", tmp_path / "fmus"], cwd=empty)
    assert proc.returncode == 0, proc.stderr[-3000:]
    built = {"QuadrotorPlant.fmu", "RHCController.fmu", "QuadrotorRHC.ssp"}
    assert {p.name for p in (tmp_path / "fmus").iterdir()} == built | {"native"}
    assert {p.name for p in (tmp_path / "fmus" / "native").iterdir()} == built
    out = tmp_path / "run"
    proc = run([cli, "simulate", "--scenario", "hover", "--out", out,
                "--fmu-dir", tmp_path / "fmus"], cwd=empty)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "hover" and metrics["steps"] == 1000
    assert metrics["fmus"] == "native"
    assert not metrics["diverged"]
    for name in ("results.csv", "outputs.png", "inputs.png", "path3d.png"):
        assert (out / name).stat().st_size > 0, name
    assert list(empty.iterdir()) == [], "the commands wrote into the working folder"
    proc = run([cli, "bench", "--quick"], cwd=empty)
    assert proc.returncode == 2 and "source checkout" in proc.stderr, proc.stderr
