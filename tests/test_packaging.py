"""The package carries its data: a wheel built from this tree, installed into a fresh virtual
environment without the source tree, generates a dataset from another folder.

The fresh environment gets the project's dependencies by a ``.pth`` line naming the test's own
``site-packages`` (nothing is downloaded); that folder holds no ``synth`` of its own (the editable
install is a finder that a ``.pth`` line does not run), so every ``synth`` module, spectral table,
preset and scene must come from the wheel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA_PACKAGES = {"synth.data.spectra": "spectra", "synth.data.render_configs": "render_configs",
                 "synth.data.scenes": "scenes"}


def test_pyproject_lists_every_package_of_the_tree():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    code = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "synth").rglob("__init__.py")}
    assert set(meta["packages"]) == code | set(DATA_PACKAGES)
    assert meta["package-dir"] == DATA_PACKAGES
    for folder in DATA_PACKAGES.values():
        assert (REPO / folder / "__init__.py").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel of a copy of the tree (the build writes build/ and *.egg-info beside its source)."""
    out = tmp_path_factory.mktemp("wheel")
    src = out / "src"
    top = {".venv", ".git", "out", "bench", "build", ".pytest_cache"}

    def ignore(folder: str, names: list[str]) -> set[str]:
        here = {n for n in names if n == "__pycache__" or n.endswith(".egg-info")}
        return here | (top & set(names) if Path(folder) == REPO else set())

    shutil.copytree(REPO, src, ignore=ignore)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                        "-q", "-w", str(out), str(src)], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("synth-*.whl")
    return whl


def test_the_wheel_holds_the_shipped_data(wheel: Path):
    names = set(zipfile.ZipFile(wheel).namelist())
    for package, folder in DATA_PACKAGES.items():
        prefix = package.replace(".", "/")
        shipped = {p.name for p in (REPO / folder).iterdir() if p.suffix in (".csv", ".yaml")}
        assert shipped and {f"{prefix}/{n}" for n in shipped} <= names, folder
    assert "synth/data/spectra/camera_qe_imx249_approx.csv" in names


def test_installed_wheel_generates_from_another_folder(wheel: Path, tmp_path: Path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(site),
                        str(wheel)], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    (site / "project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n", encoding="utf-8")
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SYNTH_SPECTRA_DIR")}
    where = subprocess.run([str(py), "-c", "import synth, synth.data, synth.rig.spectra as s; "
                            "print(synth.__file__); print(s.spectra_dir())"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout.split()
    assert all(Path(w).is_relative_to(site) for w in where), where
    out = work / "ds"
    r = subprocess.run([str(py), "-m", "synth.cli", "generate", "--config", "default", "--num", "1", "--out", str(out),
                        "--workers", "1", "--no-progress", "--set", "rig.resolution_scale=0.05",
                        "--set", "render.projector_spp=4", "--set", "render.ambient_spp=4"],
                       cwd=work, env=env, capture_output=True, text=True, check=False, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert (out / "samples" / "000000" / "disp0.pfm").is_file() and (out / "pattern.png").is_file()
    # the shipped scenes are there too: `synth render` of an example scene by its installed path
    scene = Path(subprocess.run([str(py), "-c", "from synth.data import data_dir; print(data_dir('scenes') / "
                                 "'plane_1m.yaml')"], cwd=work, env=env, capture_output=True, text=True,
                                check=True).stdout.strip())
    assert scene.is_relative_to(site) and scene.is_file()
