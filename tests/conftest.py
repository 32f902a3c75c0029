"""Shared fixtures (kept minimal)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def spectral_inputs():
    """The shipped camera QE and projector SPDs on the 5 nm grid, as the renderer takes them."""
    from synth.render.compile import SpectralInputs
    from synth.rig.spectra import WAVELENGTH_GRID_NM, camera_qe, projector_spds

    return SpectralInputs(WAVELENGTH_GRID_NM, camera_qe().values, projector_spds().values)


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    """A real tiny dataset made once per session (3 samples of 96x60, one per split, with the
    cheapest render settings) with its config, and a 1-step training run on it. Tests copy what
    they change; nothing may write into these."""
    import yaml
    from synthtest import TINY_RENDER

    from synth.cli import main

    base = tmp_path_factory.mktemp("tiny_world")
    cfg = base / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"seed": 3, **TINY_RENDER}))
    ds = base / "ds"
    assert main(["generate", "--config", str(cfg), "--num", "3", "--out", str(ds), "--workers", "1", "--no-progress"]) == 0
    run = base / "run"
    assert main(["train", "--dataset", str(ds), "--out", str(run), "--crop", "32", "64", "--batch", "1", "--steps", "1",
                 "--no-progress"]) == 0
    return {"cfg": cfg, "ds": ds, "run": run}
