"""The data shipped with synth: ``spectra/`` (the CSV spectral tables and the projector response
table), ``render_configs/`` (the presets) and ``scenes/`` (the example scene specs).

They stay at the top level of the repository and are installed with the package as the
subpackages ``synth.data.spectra``, ``synth.data.render_configs`` and ``synth.data.scenes``
(``pyproject.toml``: a package-dir mapping plus package data), so a wheel carries them and
:func:`importlib.resources.files` finds them in a source checkout, an editable install and a
plain ``pip install`` alike::

    >>> (data_dir("render_configs") / "paper.yaml").is_file()
    True
    >>> "camera_qe_imx249_approx.csv" in {p.name for p in data_dir("spectra").iterdir()}
    True
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path
from typing import Literal

__all__ = ["DATA_KINDS", "data_dir", "preset_path"]

DataKind = Literal["spectra", "render_configs", "scenes"]
DATA_KINDS: tuple[DataKind, ...] = ("spectra", "render_configs", "scenes")

# In a source checkout (this file at <checkout>/synth/data/), the three folders sit at the top of
# the checkout: let this package's path reach them, so that a checkout run from its own tree (tests,
# `python -m synth.cli` with PYTHONPATH) reads its own data, never an installed copy's. In a wheel
# they are real subfolders of synth/data/ and this finds nothing to add.
_CHECKOUT = Path(__file__).resolve().parents[2]
if (_CHECKOUT / "pyproject.toml").is_file() and all((_CHECKOUT / k / "__init__.py").is_file() for k in DATA_KINDS):
    __path__.append(str(_CHECKOUT))  # type: ignore[name-defined]  # noqa: F821 - the package's own __path__


def data_dir(kind: DataKind) -> Path:
    """The folder of one kind of shipped data (a real folder on disk: synth is never run from a zip)."""
    if kind not in DATA_KINDS:
        raise ValueError(f"unknown data kind {kind!r}; choose one of {list(DATA_KINDS)}")
    return Path(str(importlib.resources.files(f"synth.data.{kind}")))


def preset_path(name: str | Path) -> Path | None:
    """The shipped preset ``render_configs/NAME`` (``paper``, ``paper.yaml`` or
    ``render_configs/paper.yaml``), or None when there is no such preset."""
    path = Path(name)
    if path.parent not in (Path("."), Path("render_configs")):
        return None
    stem = path.name
    for candidate in (stem, f"{stem}.yaml"):
        p = data_dir("render_configs") / candidate
        if p.is_file() and p.suffix == ".yaml":
            return p
    return None
