"""The crosstalk block: the sensor's 3x3 channel mixing from the single-primary frames at full
drive, given the spectral models (the camera QE and the projector's LED spectra of the config).

The sensor model (:mod:`synth.camera.sensor`) mixes the channels' electrons, ``e_out = M e_in``.
Under primary k alone the camera's channels get ``α_k M w_k``: ``w_k`` the channel shares of the
primary's light on a surface of flat reflectance (the spectral models,
:func:`synth.io.passes.primary_channel_shares`, summing to 1) and ``α_k`` its unknown strength
(LED power, plane reflectance, geometry). Three frames give nine numbers for nine coefficients and
three strengths; the gauge that closes it is charge conservation: every column of ``M`` sums to
1 (electrons move between channels, none are made). Then ``α_k = Σ_c Y_ck`` and
``M = Y diag(1/α) W⁻¹`` with ``Y`` the black-subtracted channel means (columns k) and ``W`` the
shares (columns k). Whatever the spectral models get wrong goes into ``M``; a real rig's fitted
matrix is the one that makes the simulator's channels match the camera's for these LEDs.

References
----------
Z. Padilla, M. Servin, G. Garnica, "Fourier analysis of RGB fringe-projection profilometry and
robust phase-demodulation methods against crosstalk distortion", Optics Express 24(14), 2016.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.fit.blocks import FIT_BLOCKS, BlockResult, Estimate, FitBlock, FitContext
from synth.fit.captures import CaptureSet


def spectral_shares(cfg) -> np.ndarray:
    """``W`` [3 channels, 3 primaries]: column k the channel shares of primary k (sum 1)."""
    from synth.io.passes import primary_channel_shares
    from synth.render.compile import SpectralInputs, qe_bands
    from synth.rig.spectra import WAVELENGTH_GRID_NM, camera_qe, projector_spds

    spectra = SpectralInputs(np.asarray(WAVELENGTH_GRID_NM), np.asarray(camera_qe(cfg.rig.camera_qe).values),
                             np.asarray(projector_spds(cfg.rig.projector.spds).values))
    return primary_channel_shares(qe_bands(spectra), spectra.projector_spd, spectra.wavelength_nm).T


def crosstalk_statistics(cs: CaptureSet, ctx: FitContext, results) -> dict[str, Any]:
    st = results["response"].statistics
    missing = [p for p in "RGB" if p not in st["curves"]]
    if missing:
        raise ConfigError(f"crosstalk needs the three single-primary frames: missing primary {', '.join(missing)}")
    return {"y": [st["curves"][p]["y"][-1] for p in "RGB"],
            "curves": {p: st["curves"][p]["y"] for p in "RGB"},
            "sigma": float(np.mean([st["curves"][p]["sigma"] for p in "RGB"]))}


def solve_crosstalk(y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(M, α)`` from ``Y`` [3 channels, 3 primaries] and the shares ``W`` (columns summing to 1),
    with the columns of M summing to 1."""
    alpha = y.sum(axis=0)
    return y @ np.diag(1.0 / alpha) @ np.linalg.inv(w), alpha


def crosstalk_fit(st: dict[str, Any], ctx: FitContext, results) -> BlockResult:
    y = np.asarray(st["y"], dtype=np.float64).T  # [channel, primary]
    w = spectral_shares(ctx.cfg)
    m, alpha = solve_crosstalk(y, w)
    # uncertainty: the frames' noise propagated (Monte Carlo over the channel means)
    rng = np.random.default_rng(0)
    draws = [solve_crosstalk(y + rng.normal(0.0, st["sigma"], y.shape), w)[0] for _ in range(200)]
    sigma = np.std(draws, axis=0)
    # residual: how far the lower levels leave the direction the fit predicts for their primary
    res = []
    for k, p in enumerate("RGB"):
        u = (m @ w[:, k]) / np.linalg.norm(m @ w[:, k])
        for v in np.asarray(st["curves"][p], dtype=np.float64)[1:]:
            if np.linalg.norm(v) > 0:
                res.append(float(np.linalg.norm(v - (v @ u) * u) / np.linalg.norm(v)))
    mat = [[round(float(x), 6) for x in row] for row in m]
    est = [Estimate("camera.sensor.crosstalk_matrix", mat, sigma.tolist(), float(np.sqrt(np.mean(np.square(res)))),
                    "", overlay={"camera.sensor.crosstalk": None, "camera.sensor.crosstalk_matrix": mat},
                    note="columns sum to 1 (charge conservation); residual: RMS of the single-primary frames' "
                         "channel vectors off the predicted direction, relative")]
    model = {"shares": w.tolist(), "alpha": alpha.tolist()}
    return BlockResult("crosstalk", est, st, model)


FIT_BLOCKS.add("crosstalk", FitBlock(
    "crosstalk", ("response",), ("sensor", "response"), crosstalk_statistics, crosstalk_fit, None,
    keys=("camera.sensor.crosstalk_matrix",),
    doc="3x3 channel crosstalk from the single-primary frames and the spectral models"))
