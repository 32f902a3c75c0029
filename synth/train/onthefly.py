"""Re-develop a sample's stored linear passes with sensor/ISP/PPN parameters drawn per item.

``proj{0,1}.exr`` / ``amb{0,1}.exr`` (written with ``export.write_linear_passes``) hold the
QE-weighted radiance of the projector and ambient passes. :func:`develop_sample` runs the same
:func:`synth.camera.pipeline.develop_pair` as ``synth generate`` on them, with the dataset's own
config (``config.yaml`` of the root) in which the keys of ``ranges`` are replaced by values drawn
uniformly from their ranges. Keys are full config paths, e.g. ``camera.sensor.exposure_s``,
``camera.sensor.dark_noise_e``, ``camera.isp.exposure_scale``, ``ppn.min_modulation``; ``camera.sensor.*``
changes both cameras unless the config sets ``camera.sensor_right``.

Seeding: :func:`item_rngs` derives two independent streams from ``(seed, epoch, index)``, one
for the parameters and one for the temporal sensor noise, so an item is reproducible, differs
between epochs, and does not depend on the DataLoader's worker count or order.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError


def item_rngs(seed: int, epoch: int, index: int) -> tuple[np.random.Generator, int]:
    """(parameter generator, sensor-noise sample seed) of item ``index`` in ``epoch``."""
    ss = np.random.SeedSequence([int(seed), int(epoch), int(index)])
    params_ss, noise_ss = ss.spawn(2)
    return np.random.default_rng(params_ss), int(noise_ss.generate_state(1, dtype=np.uint64)[0] >> 1)


@dataclass(frozen=True)
class OnTheFlyConfig:
    """Parameter ranges for on-the-fly development.

    Attributes
    ----------
    ranges
        config path -> (min, max), drawn uniformly per item (an int range draws integers).
    log_uniform
        config paths drawn log-uniformly instead (e.g. exposure, gains).
    output
        ``"ppn"`` (the network-ready PPN encoding, ppn_u8) or ``"rgb"`` (the 8-bit ISP image).
    """

    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    log_uniform: tuple[str, ...] = ()
    output: str = "ppn"

    def __post_init__(self) -> None:
        if self.output not in ("ppn", "rgb"):
            raise ConfigError(f"onthefly.output: {self.output!r} is not 'ppn' or 'rgb'")
        for k, r in self.ranges.items():
            if len(r) != 2 or not r[0] <= r[1]:
                raise ConfigError(f"onthefly.ranges[{k!r}]: expected (min, max) with min <= max, got {r!r}")
            if k in self.log_uniform and r[0] <= 0:
                raise ConfigError(f"onthefly.ranges[{k!r}]: a log-uniform range must be > 0, got {r!r}")

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        out: dict[str, Any] = {}
        for k in sorted(self.ranges):
            lo, hi = self.ranges[k]
            if isinstance(lo, int) and isinstance(hi, int) and k not in self.log_uniform:
                out[k] = int(rng.integers(lo, hi + 1))
            elif k in self.log_uniform:
                out[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
            else:
                out[k] = float(rng.uniform(lo, hi))
        return out


@lru_cache(maxsize=16)
def _root_config_dict(root: str) -> dict[str, Any]:
    from synth.config import config_to_dict, load_config

    p = Path(root) / "config.yaml"
    if not p.is_file():
        raise ConfigError(f"input 'ppn_onthefly': {p} is missing (the dataset root's resolved config)")
    return config_to_dict(load_config(p))


def config_with(root: str | Path, values: Mapping[str, Any]):
    """The root's :class:`~synth.config.GenerateConfig` with ``values`` (path -> value) set."""
    from synth.config import config_from_dict

    data = copy.deepcopy(_root_config_dict(str(root)))
    for path, value in values.items():
        cur = data
        parts = path.split(".")
        for p in parts[:-1]:
            if not isinstance(cur.get(p), dict):
                cur[p] = {} if cur.get(p) is None else cur[p]
                if not isinstance(cur[p], dict):
                    raise ConfigError(f"onthefly.ranges: {path!r}: {p!r} is not a config section")
            cur = cur[p]
        cur[parts[-1]] = value
    return config_from_dict(data, f"onthefly.ranges ({root}/config.yaml)")


def develop_sample(
    root: str | Path, folder: str | Path, cfg: OnTheFlyConfig, seed: int, epoch: int, index: int
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Left and right uint8 [H, W, 3] images of ``cfg.output`` and the drawn parameters."""
    from synth.camera.pipeline import develop_pair, resolve_illuminant
    from synth.pipeline import context_for
    from synth.io import read_exr, read_png
    from synth.io.passes import read_pass
    from synth.scene.spec import load_scene

    folder = Path(folder)
    rng, noise_seed = item_rngs(seed, epoch, index)
    values = cfg.draw(rng)
    gcfg = config_with(root, values)
    passes = {}
    for name in ("proj0", "amb0", "proj1", "amb1"):
        p = folder / f"{name}.exr"
        if not p.is_file():
            raise ConfigError(f"input 'ppn_onthefly': {p} is missing (generate with export.write_linear_passes=true)")
        passes[name] = read_pass(p)
    spec = load_scene(folder / "scene.yaml")
    ctx = context_for(gcfg)
    illum = resolve_illuminant(gcfg.camera.wb_illuminant, spec.ambient.illuminant, ctx.projector_white)
    cams = develop_pair((passes["proj0"].total, passes["proj1"].total), (passes["amb0"].total, passes["amb1"].total),
                        ctx.camera_setups(), gcfg.ppn, illum, noise_seed,
                        (passes["proj0"].primaries, passes["proj1"].primaries),
                        tuple(read_exr(folder / f"depth{i}.exr")["Z"] for i in (0, 1)),
                        tuple(read_png(folder / f"mask{i}lit.png") > 127 for i in (0, 1)))
    pick = (lambda c: c.ppn_u8) if cfg.output == "ppn" else (lambda c: c.rgb_u8)
    return pick(cams[0]), pick(cams[1]), {"params": values, "noise_seed": noise_seed}
