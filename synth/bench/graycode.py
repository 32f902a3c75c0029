"""Cost of one simulated Gray-code GT measurement (``synth.studies.graycode``) per sample.

``python -m synth.bench.graycode [--scales 0.05,0.3333] [--out DIR]`` prints a JSON dict: for
each render scale, the renders (basis, ambient, GT, and what direct rendering of every frame
would need), the seconds of rendering, capture (sensor + ISP of every frame), decoding and
evaluation, the per-sweep-point cost (sensor stage only) and the decode accuracy on the analytic
plane ``scenes/plane_1m.yaml``. The default scales are the test size (96x60) and the demo size
(1/3: 640x400); the demo size takes about a minute on two cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

DEMO_SCALE = 1.0 / 3.0
SMALL_SCALE = 0.05


def bench_graycode(tmp_dir: str | Path, scales: tuple[float, ...] = (SMALL_SCALE, DEMO_SCALE), scene: str | Path | None = None,
                   seed: int = 0, keep: dict | None = None) -> dict[str, Any]:
    """Simulate the Gray-code measurement of ``scene`` (default: the analytic plane) at each
    scale and return the cost per sample; the report files go to ``tmp_dir/scale_<s>``
    (``keep``, if given, receives ``(ctx, result, renders)`` per scale for further study)."""
    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.studies.graycode import GraycodeConfig, camera_configs, measure, simulate_graycode, write_result
    from synth.scene.spec import load_scene

    from synth.data import data_dir

    scene = Path(scene) if scene is not None else data_dir("scenes") / "plane_1m.yaml"
    spec = load_scene(scene)
    out: dict[str, Any] = {"scene": str(scene), "scales": {}}
    for s in scales:
        ctx = GenerationContext.build(load_config(None, [f"rig.resolution_scale={s}"]))
        gc = GraycodeConfig()
        t0 = time.perf_counter()
        result, renders = simulate_graycode(ctx, spec, gc, seed)
        wall = time.perf_counter() - t0
        write_result(Path(tmp_dir) / f"scale_{s:.4g}", result, renders, gc)
        if keep is not None:
            keep[f"{s:.4g}"] = (ctx, result, renders)
        setups = camera_configs(ctx, {"ambient_level": 2.0})
        t1 = time.perf_counter()
        measure(renders, setups, ctx.projector_white, gc, ctx.rig, seed)
        sweep_point_s = time.perf_counter() - t1
        ideal = measure(renders, *camera_configs(ctx), "projector", gc.model_copy(update={"capture": "ideal"}), ctx.rig, seed)
        c = result.cost
        out["scales"][f"{s:.4g}"] = {
            "resolution": c["resolution"],
            "period_px": renders.seq.period_px,
            "gray_bits": renders.seq.n_bits,
            "frames": c["frames"],
            "basis_images": c["basis_images"],
            "renders": c["renders"],
            "seconds": {k: c[k] for k in ("render_projector_s", "render_ambient_and_gt_s", "render_s", "capture_s", "decode_s", "evaluate_s", "total_s")},
            "wall_s": wall,
            "sweep_point_s": sweep_point_s,
            "noisy_sensor": {k: result.metrics[k] for k in ("epe_px", "rms_px", "median_error_px", "bad_0p5", "bad_1", "bad_2", "coverage")},
            "noise_free": {k: ideal.metrics[k] for k in ("epe_px", "rms_px", "median_error_px", "bad_0p5", "bad_1", "bad_2", "coverage")},
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scales", default=f"{SMALL_SCALE},{DEMO_SCALE:.6f}", help="comma-separated rig.resolution_scale values")
    p.add_argument("--out", type=Path, default=None, help="where the report files go (default: a temporary folder)")
    args = p.parse_args(argv)
    scales = tuple(float(v) for v in args.scales.split(","))
    if args.out is None:
        with tempfile.TemporaryDirectory() as d:
            res = bench_graycode(d, scales)
    else:
        res = bench_graycode(args.out, scales)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
