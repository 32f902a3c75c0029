"""Running the fit: every block in order, the fitted overlay, and the closure.

:func:`fit_captures` runs the blocks of :data:`synth.fit.blocks.FIT_BLOCKS` (registry order, which
respects their dependencies) on a capture set; :func:`fitted_overlay` collects the fitted values
as a dotted-key config overlay (``fitted.yaml``), checked against the config so that
``synth generate --config C --set-file FIT/fitted.yaml`` accepts it; :func:`closure` simulates
the captures' protocol again with the fitted parameters and compares each block's statistics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synth.config import GenerateConfig
from synth.errors import ConfigError, InputFileError
from synth.fit import crosstalk, lens, projector_focus, response, sensor, vignetting  # noqa: F401  (register the blocks)
from synth.fit.blocks import FIT_BLOCKS, BlockResult, FitContext, not_fitted
from synth.fit.captures import CaptureSet, CapturesFile
from synth.fit.parameters import FIT_PARAMETERS

__all__ = ["FitOutcome", "closure", "fit_captures", "fitted_overlay"]


@dataclass
class FitOutcome:
    results: dict[str, BlockResult]
    overlay: dict[str, Any]
    dropped: dict[str, str] = field(default_factory=dict)
    timing_s: dict[str, float] = field(default_factory=dict)

    def estimates(self) -> dict[str, dict[str, Any]]:
        out = {}
        for r in self.results.values():
            for e in r.estimates:
                out[e.key] = {**e.as_json(), "block": r.name}
                if e.key in self.dropped:
                    out[e.key].update(fitted=False, in_fitted_yaml=False, reason=self.dropped[e.key])
        return out


def fit_context(cs: CaptureSet, cfg: GenerateConfig) -> FitContext:
    from synth.rig.geometry import build_rig

    rig = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px)
    s = cs.spec
    cam = rig.left
    if (s.width_px, s.height_px) != (cam.width_px, cam.height_px):
        raise InputFileError(f"{cs.root / 'captures.yaml'}: the captures are {s.width_px}x{s.height_px} px, the "
                             f"config's camera {cam.width_px}x{cam.height_px} (rig.camera x rig.resolution_scale)")
    if s.bayer_pattern != cfg.camera.sensor.bayer_pattern:
        raise InputFileError(f"{cs.root / 'captures.yaml'}: bayer_pattern {s.bayer_pattern} but the config's "
                             f"camera.sensor.bayer_pattern is {cfg.camera.sensor.bayer_pattern}")
    if s.bit_depth != cfg.camera.sensor.bit_depth:
        raise InputFileError(f"{cs.root / 'captures.yaml'}: bit_depth {s.bit_depth} but the config's "
                             f"camera.sensor.bit_depth is {cfg.camera.sensor.bit_depth}")
    return FitContext(cfg, rig, cs)


def fit_captures(cs: CaptureSet, cfg: GenerateConfig, progress=None) -> FitOutcome:
    """Every block on the captures; blocks without captures, or whose prerequisites were not
    fitted, are reported as not fitted."""
    say = progress or (lambda s: None)
    ctx = fit_context(cs, cfg)
    results: dict[str, BlockResult] = {}
    timing: dict[str, float] = {}
    for name in block_order():
        block = FIT_BLOCKS[name]
        t0 = time.perf_counter()
        present = [k for k in block.kinds if cs.of_kind(k)]
        if not present:
            why = f"no {' / '.join(block.kinds)} captures"
            results[name] = BlockResult(name, [not_fitted(k, why) for k in block.keys], fitted=False, reason=why)
            continue
        missing = [d for d in block.depends if d not in results or not results[d].fitted]
        if missing:
            why = f"needs the {', '.join(missing)} fit first, which was not done"
            results[name] = BlockResult(name, [not_fitted(k, why) for k in block.keys], fitted=False, reason=why)
            continue
        say(f"fit: {name}")
        stats = block.statistics(cs, ctx, results)
        results[name] = block.fit(stats, ctx, results)
        timing[name] = time.perf_counter() - t0
    overlay, dropped = fitted_overlay(results, cfg)
    return FitOutcome(results, overlay, dropped, timing)


def block_order() -> list[str]:
    """The blocks in an order where every block comes after those it depends on (registry order otherwise)."""
    done: list[str] = []
    pending = list(FIT_BLOCKS)
    while pending:
        ready = [n for n in pending if all(d in done for d in FIT_BLOCKS[n].depends)]
        if not ready:
            raise ValueError(f"fit blocks with unmet or circular dependencies: {pending}")
        done.append(ready[0])
        pending.remove(ready[0])
    return done


def fitted_overlay(results: dict[str, BlockResult], cfg: GenerateConfig) -> tuple[dict[str, Any], dict[str, str]]:
    """The fitted values as a dotted-key overlay, and the keys dropped because the config refuses
    them (key -> the config's message)."""
    from synth.fit.simulate import apply_overlay

    overlay: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for r in results.values():
        for e in r.estimates:
            if e.fitted and e.overlay:
                for k, v in e.overlay.items():
                    overlay[k] = v
                    owner[k] = e.key
    dropped: dict[str, str] = {}
    for _ in range(len(overlay) + 1):
        try:
            apply_overlay(cfg, overlay)
            break
        except ConfigError as exc:
            text = str(exc)
            bad = [k for k in overlay if k in text] or list(overlay)[-1:]
            for k in bad:
                dropped[owner.get(k, k)] = f"the config refuses the fitted value: {text}"
                for kk in [kk for kk, o in owner.items() if o == owner.get(k, k)]:
                    overlay.pop(kk, None)
    return overlay, dropped


class MemoryCaptureSet(CaptureSet):
    """A capture set whose frames are arrays in memory (the closure's)."""

    def __init__(self, spec: CapturesFile, frames: dict[str, np.ndarray]) -> None:
        super().__init__(spec, root=__import__("pathlib").Path("<closure>"))
        self._frames = frames

    def frame(self, cap):
        out = self._frames[cap.name].astype(np.float64)
        out.setflags(write=False)
        return out


def closure(cs: CaptureSet, cfg: GenerateConfig, outcome: FitOutcome, seed: int, progress=None) -> dict[str, Any]:
    """Simulate the captures' protocol with the fitted parameters (the config elsewhere) and compare
    each fitted block's statistics with the captures'."""
    from synth.fit.simulate import apply_overlay, simulate_protocol

    t0 = time.perf_counter()
    fitted = [n for n, r in outcome.results.items() if r.fitted]
    kinds = tuple(sorted({k for n in fitted for k in FIT_BLOCKS[n].kinds} | {"dark", "saturation"}))
    ccfg = apply_overlay(cfg, outcome.overlay)
    caps, frames, info = simulate_protocol(ccfg, cs.spec, seed, choose_settings=False, rgb=False, kinds=kinds,
                                           progress=progress)
    raw = {f.capture.name: f.raw for f in frames}
    mem = MemoryCaptureSet(caps, raw)
    ctx = fit_context(mem, cfg)
    out: dict[str, Any] = {}
    for name in fitted:
        block = FIT_BLOCKS[name]
        if block.compare is None:
            continue
        summary = block.summary or (lambda s: s)
        try:
            stats = summary(block.statistics(mem, ctx, outcome.results))
        except ConfigError as exc:  # e.g. the simulated plane is darker than the real one: not saturated
            out[name] = {"residuals": {}, "closure_statistics": None, "unavailable": str(exc)}
            continue
        out[name] = {"residuals": block.compare(outcome.results[name].statistics, stats), "closure_statistics": stats}
    out["_cost"] = {"renders": info.renders, "render_s": info.render_s, "optics_s": info.optics_s,
                    "sensor_s": info.sensor_s, "total_s": time.perf_counter() - t0}
    return out


def parameter_keys() -> list[str]:
    return list(FIT_PARAMETERS)
