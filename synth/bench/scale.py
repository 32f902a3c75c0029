"""Scaling benchmarks: samples/s over executors, and this machine's ray-casting floor.

:func:`bench_scaling` times ``synth generate`` (real CLI, subprocesses) with 1 worker, 2 local
workers and Ray with 2 CPUs on a small config; :func:`ray_throughput_floor` measures how many
rays per second Mitsuba/Embree intersects here, which the main bench multiplies by the rays each
pass needs (``W * H * spp * renders``) for a lower bound on render time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]


def _generate_seconds(out: Path, num: int, overrides: list[str], extra: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "synth.cli", "generate", "--num", str(num), "--out", str(out), "--no-progress"]
    for o in overrides:
        cmd += ["--set", o]
    t0 = time.perf_counter()
    r = subprocess.run(cmd + extra, capture_output=True, text=True, env=env, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd + extra)} -> {r.returncode}\n{r.stderr[-2000:]}")
    return time.perf_counter() - t0


def bench_scaling(tmp_dir: str | Path, num: int = 4, resolution_scale: float = 0.2,
                  overrides: tuple[str, ...] = ()) -> dict[str, Any]:
    """Samples/s of ``synth generate`` with 1 vs 2 local workers and 2 Ray workers.

    Wall time includes process start-up, the pool's spawn and Ray's start, as a user sees it.
    Returns ``{"samples_per_s": {...}, "seconds": {...}, "ratio_local_2_vs_1": r, "ratio_ray_2_vs_1": r,
    "target_ratio": 1.8, "num": num, "cores": c}``.
    """
    from synth.dataset.executors import available_cores

    tmp = Path(tmp_dir)
    ov = [f"rig.resolution_scale={resolution_scale}", *overrides]
    runs = {"local_1": ["--workers", "1"], "local_2": ["--workers", "2"], "ray_2": ["--executor", "ray", "--workers", "2"]}
    seconds: dict[str, float] = {}
    for name, extra in runs.items():
        if name.startswith("ray"):
            try:
                import ray  # noqa: F401
            except ImportError:
                continue
        seconds[name] = _generate_seconds(tmp / f"bench_{name}", num, ov, extra)
    rate = {k: num / v for k, v in seconds.items()}
    return {
        "num": num,
        "resolution_scale": resolution_scale,
        "cores": available_cores(),
        "seconds": seconds,
        "samples_per_s": rate,
        "ratio_local_2_vs_1": rate["local_2"] / rate["local_1"],
        "ratio_ray_2_vs_1": rate["ray_2"] / rate["local_1"] if "ray_2" in rate else None,
        "target_ratio": 1.8,
    }


def ray_throughput_floor(n_rays: int = 4_000_000, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Rays per second of ``scene.ray_intersect`` on this machine (Mitsuba's Embree/LLVM path).

    A scene is sampled from the default config (seed ``seed``) and compiled as for the projector
    pass; ``n_rays`` rays from the left camera's centre in random directions inside its field of
    view are intersected once for warm-up (kernel compilation) and then timed ``repeats`` times.
    """
    import numpy as np

    from synth.render.backend import mitsuba
    from synth.config import load_config
    from synth.dataset.writer import sample_seed
    from synth.pipeline import GenerationContext
    from synth.render.compile import compile_scene
    from synth.scene.sampler import sample_scene

    mi = mitsuba()
    import drjit as dr

    ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05"]))
    spec = sample_scene(ctx.cfg.scene, sample_seed(seed, 0), ctx.scene_rig)
    scene = mi.load_dict(compile_scene(spec, ctx.rig, ctx.pattern.rgb, ctx.spectra, "projector", spp=1, max_depth=2,
                                       sampler="independent", projector_spectral=ctx.cfg.render.projector_spectral))
    rng = np.random.default_rng(seed)
    tx, ty = 0.5 * ctx.rig.left.width_px / ctx.rig.left.fx_px, 0.5 * ctx.rig.left.height_px / ctx.rig.left.fy_px
    d = np.stack([rng.uniform(-tx, tx, n_rays), rng.uniform(-ty, ty, n_rays), np.ones(n_rays)], 0)
    d /= np.linalg.norm(d, axis=0)
    # the rig frame is OpenCV's (x right, y down, z forward); Mitsuba's scene is built in it
    o = mi.Point3f(0.0, 0.0, 0.0)
    rays = mi.Ray3f(o, mi.Vector3f(d[0].astype(np.float32), d[1].astype(np.float32), d[2].astype(np.float32)))
    dr.eval(rays)

    def once() -> tuple[float, float]:
        t0 = time.perf_counter()
        si = scene.ray_intersect(rays)
        hit = si.is_valid()
        dr.eval(si.t, hit)
        dr.sync_thread()
        return time.perf_counter() - t0, float(dr.count(hit)[0] if hasattr(dr.count(hit), "__getitem__") else dr.count(hit))

    once()
    times, hits = zip(*(once() for _ in range(repeats)))
    best = min(times)
    return {
        "rays": n_rays,
        "seconds_best": best,
        "rays_per_s": n_rays / best,
        "hit_fraction": hits[0] / n_rays,
        "threads": dr.thread_count(),
        "variant": mi.variant(),
    }


if __name__ == "__main__":  # pragma: no cover - manual use
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        print(json.dumps({"floor": ray_throughput_floor(), "scaling": bench_scaling(t)}, indent=2))
