"""Shared fixtures (kept minimal)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def spectral_inputs():
    """The shipped camera QE and projector SPDs on the 5 nm grid, as the renderer takes them."""
    from synth.render.compile import SpectralInputs
    from synth.rig.spectra import WAVELENGTH_GRID_NM, camera_qe, projector_spds

    return SpectralInputs(WAVELENGTH_GRID_NM, camera_qe().values, projector_spds().values)
