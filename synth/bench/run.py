"""``make bench``: speed and memory figures, written as a Markdown table and JSON.

Run ``python -m synth.bench --out bench/results [--only NAME ...] [--quick]``. Each section is
a function registered in :data:`BENCHMARKS` that returns a list of rows (dicts with ``name``,
``value``, ``unit`` and optional ``target`` / ``note``). Sections measure side by side in one
run, on the machine at hand; nothing here is a hard-coded figure.

Rendering sections run ``synth generate`` in a fresh subprocess per configuration, so the peak
RSS is that process's own and the first sample's JIT compilation is reported separately from
the steady state.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from synth.registry import Registry

Row = dict[str, Any]
BENCHMARKS: Registry[Callable[[Path, bool], list[Row]]] = Registry("benchmark")


RESULTS: dict[str, Any] = {}  # figures shared between sections of one run (e.g. re-render vs sweep)


def _generate(tmp: Path, name: str, num: int, config: str | None, overrides: list[str], env: dict | None = None) -> dict[str, Any]:
    """Run ``synth generate`` in a subprocess; per-sample seconds from meta.json, peak RSS."""
    out = tmp / name
    # one worker: per-pair latency with both cores' Dr.Jit threads (the scaling section measures workers)
    cmd = [sys.executable, "-m", "synth.cli", "generate", "--num", str(num), "--out", str(out), "--no-progress", "--workers", "1"]
    if config:
        cmd += ["--config", config]
    for o in overrides:
        cmd += ["--set", o]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    metas = [json.loads((p / "meta.json").read_text()) for p in sorted((out / "samples").iterdir())]
    totals = [m["timing_s"]["total_s"] for m in metas]
    stages = {k: [m["timing_s"].get(k, 0.0) for m in metas] for k in metas[0]["timing_s"]}
    meta0 = metas[0]
    return {
        "wall_s": wall,
        "first_s": totals[0],
        "steady_s": sum(totals[1:]) / max(1, len(totals) - 1) if len(totals) > 1 else totals[0],
        "stages_steady_s": {k: (sum(v[1:]) / (len(v) - 1) if len(v) > 1 else v[0]) for k, v in stages.items()},
        "peak_rss_mib": max(peak_kb, before) / 1024.0,
        "resolution": f"{meta0['rig']['width_px']}x{meta0['rig']['height_px']}",
        "render": meta0["config"]["render"],
        "out": out,
    }


def _render_rows(label: str, res: dict[str, Any], target_s: float | None) -> list[Row]:
    rcfg = res["render"]
    n_proj = {"exact": 9, "primary": 3, "factorised": 3}.get(rcfg.get("projector_spectral", "exact"), "?")
    note = (f"{res['resolution']}; projector {rcfg.get('projector_spectral')} {rcfg['projector_spp']} spp x {n_proj} renders (depth {rcfg['projector_max_depth']}), "
            f"ambient {rcfg['ambient_spp']} spp x 3 renders (depth {rcfg['ambient_max_depth']})")
    rows = [
        {"name": f"{label}: seconds per stereo pair with GT (steady state)", "value": res["steady_s"], "unit": "s",
         "target": f"<= {target_s} s" if target_s else "", "note": note},
        {"name": f"{label}: first pair (includes JIT compilation)", "value": res["first_s"], "unit": "s", "note": ""},
        {"name": f"{label}: peak RSS of the generate process", "value": res["peak_rss_mib"], "unit": "MiB", "note": ""},
    ]
    for k, v in res["stages_steady_s"].items():
        if k != "total_s":
            rows.append({"name": f"{label}: stage {k.removesuffix('_s')}", "value": v, "unit": "s", "note": ""})
    return rows


@BENCHMARKS.register("default")
def bench_default(tmp: Path, quick: bool) -> list[Row]:
    """render_configs/default.yaml (the demo preset)."""
    res = _generate(tmp, "default", 2 if quick else 4, "render_configs/default.yaml", [])
    return _render_rows("default.yaml", res, 10.0)


@BENCHMARKS.register("fullres")
def bench_fullres(tmp: Path, quick: bool) -> list[Row]:
    """Full resolution (1920x1200): the paper preset, and 16 spp in both passes."""
    rows = []
    res = _generate(tmp, "paper", 2, "render_configs/paper.yaml", [])
    RESULTS["paper"] = res
    rows += _render_rows("paper.yaml (1920x1200)", res, 45.0)
    if not quick:
        res16 = _generate(tmp, "fullres16", 2, "render_configs/paper.yaml", ["render.projector_spp=16", "render.ambient_spp=16"])
        rows += _render_rows("1920x1200, 16 spp in both passes", res16, 45.0)[:3]
    return rows


@BENCHMARKS.register("sweep")
def bench_sweep_section(tmp: Path, quick: bool) -> list[Row]:
    """One sweep variant of a full-resolution pair (sensor + ISP + PPN + write), and the ratio
    of the re-render time (the paper preset, measured in this run) to it."""
    from synth.bench.sweep import bench_sweep

    r = bench_sweep(tmp / "sweep", repeats=2 if quick else 3)
    rows = [
        {"name": "sweep: one variant of a 1920x1200 pair (sensor+ISP+PPN+write, both cameras)", "value": r["variant_pair_s"], "unit": "s", "target": "<= 1.0 s", "note": ""},
        {"name": "sweep: of which sensor+ISP+PPN", "value": r["variant_pair_camera_pipeline_s"], "unit": "s", "note": "both cameras in two threads"},
        {"name": "sweep: of which writing im/raw/ppn files", "value": r["variant_pair_write_s"], "unit": "s", "note": "thread pool"},
        {"name": "sensor throughput (one camera)", "value": r["sensor_mpix_per_s"], "unit": "MPix/s", "note": "EMVA chain incl. Poisson shot noise"},
        {"name": "ISP throughput (one camera)", "value": r["isp_mpix_per_s"], "unit": "MPix/s", "note": "demosaic EA + WB/CCM + tone"},
        {"name": "numpy copy reference (float32 RGB, same size)", "value": r["copy_float32_rgb_mpix_per_s"], "unit": "MPix/s", "note": f"{r['copy_float32_rgb_gb_per_s']:.2f} GB/s"},
    ]
    if "paper" in RESULTS:
        ratio = RESULTS["paper"]["steady_s"] / r["variant_pair_s"]
        rows.append({"name": "re-render / sweep-variant time (1920x1200 pair)", "value": ratio, "unit": "x", "target": ">= 30x", "note": "paper.yaml steady state / variant"})
    return rows


@BENCHMARKS.register("scaling")
def bench_scaling_section(tmp: Path, quick: bool) -> list[Row]:
    """Samples/s with 1 vs 2 local workers and 2 Ray workers."""
    from synth.bench.scale import bench_scaling

    r = bench_scaling(tmp / "scaling", num=4 if quick else 6, resolution_scale=0.2)
    rows = [{"name": f"generate samples/s, {k}", "value": v, "unit": "samples/s", "note": f"resolution_scale {r['resolution_scale']}, {r['num']} samples"}
            for k, v in r["samples_per_s"].items()]
    rows.append({"name": "scaling: 2 local workers vs 1", "value": r["ratio_local_2_vs_1"], "unit": "x", "target": ">= 1.8x", "note": f"{r['cores']} cores"})
    if r.get("ratio_ray_2_vs_1") is not None:
        rows.append({"name": "scaling: 2 Ray workers vs 1 local", "value": r["ratio_ray_2_vs_1"], "unit": "x", "target": ">= 1.8x", "note": ""})
    return rows


@BENCHMARKS.register("rays")
def bench_rays(tmp: Path, quick: bool) -> list[Row]:
    """Measured Embree ray throughput, times the rays each pass needs, against the actual render
    time of the paper preset (measured in this run)."""
    from synth.bench.scale import ray_throughput_floor

    r = ray_throughput_floor(n_rays=1_000_000 if quick else 4_000_000)
    rays_per_s = r["rays_per_s"]
    rows = [{"name": "ray throughput (scene.ray_intersect, sampled scene)", "value": rays_per_s / 1e6, "unit": "M rays/s",
             "note": f"{r['rays']} rays, {r['threads']} threads, {r['variant']}"}]
    if "paper" in RESULTS:
        res = RESULTS["paper"]
        w, h = (int(x) for x in res["resolution"].split("x"))
        rc = res["render"]
        # rays per camera sample: camera ray + shadow ray per path vertex, + bounce rays
        proj_rays = 9 * rc["projector_spp"] * (2 * (rc["projector_max_depth"] - 1))
        amb_rays = 3 * rc["ambient_spp"] * 3  # direct: camera ray, emitter shadow ray, BSDF ray
        for name, per_px, actual in (("projector", proj_rays, res["stages_steady_s"].get("projector_s")),
                                     ("ambient", amb_rays, res["stages_steady_s"].get("ambient_s"))):
            if actual:
                floor = 2 * w * h * per_px / rays_per_s
                rows.append({"name": f"{name} pass: render time / ray-throughput floor", "value": actual / floor, "unit": "x",
                             "note": f"floor {floor:.1f} s for {2 * w * h * per_px / 1e6:.0f} M rays, actual {actual:.1f} s"})
    return rows


@BENCHMARKS.register("scenes")
def bench_scenes(tmp: Path, quick: bool) -> list[Row]:
    """Seconds per pair against object count (1, 8, 32) and resolution (default preset)."""
    rows = []
    for n in (1, 8, 32):
        ov = [f"scene.min_objects={n}", f"scene.max_objects={n}"]
        if n > 8:
            ov += ["scene.max_overlap=0.3"]
        res = _generate(tmp, f"objects{n}", 2, "render_configs/default.yaml", ov)
        rows.append({"name": f"default.yaml, {n} objects: seconds per pair", "value": res["steady_s"], "unit": "s", "note": res["resolution"]})
    for scale in ((1 / 6, 1 / 3) if quick else (1 / 6, 1 / 3, 2 / 3)):
        res = _generate(tmp, f"scale{scale:.3f}", 2, "render_configs/default.yaml", [f"rig.resolution_scale={scale}"])
        rows.append({"name": f"default.yaml at {res['resolution']}: seconds per pair", "value": res["steady_s"], "unit": "s", "note": ""})
    return rows


@BENCHMARKS.register("graycode")
def bench_graycode_section(tmp: Path, quick: bool) -> list[Row]:
    """Cost per sample of the simulated Gray-code capture."""
    from synth.bench.graycode import bench_graycode

    r = bench_graycode(tmp / "graycode", scales=(0.05,) if quick else (0.05, 1 / 3))
    rows = []
    for e in r["scales"].values():
        res = "x".join(str(v) for v in e["resolution"])
        n = e["renders"]
        rn = f"{n['total']} renders (direct rendering of every frame: {n['naive_projector_exact']} projector renders)" if isinstance(n, dict) else f"{n} renders"
        rows.append({"name": f"graycode: seconds per sample at {res}", "value": e["seconds"]["total_s"], "unit": "s",
                     "note": f"{rn} for {e['frames']} frames; plane at 1 m: EPE {e['noisy_sensor']['epe_px']:.3f} px "
                             f"(sensor noise), RMS {e['noise_free']['rms_px']:.3f} px (noise-free)"})
        rows.append({"name": f"graycode: each further sensor sweep point at {res}", "value": e["sweep_point_s"], "unit": "s", "note": "reuses the renders"})
    return rows


@BENCHMARKS.register("gpu")
def bench_gpu(tmp: Path, quick: bool) -> list[Row]:
    """The full-resolution table with cuda_ad_spectral, where a CUDA GPU is present."""
    from synth.render.backend import _cuda_available

    if not _cuda_available():
        return [{"name": "cuda_ad_spectral, paper.yaml: seconds per pair", "value": "not measured", "unit": "", "target": "<= 2 s on one H100",
                 "note": "no CUDA GPU on this machine"}]
    res = _generate(tmp, "paper_cuda", 3, "render_configs/paper.yaml", [], env={"SYNTH_VARIANT": "cuda_ad_spectral"})
    return _render_rows("cuda_ad_spectral, paper.yaml", res, 2.0)


def machine_info() -> dict[str, Any]:
    info = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}
    try:
        import drjit
        import mitsuba

        info.update(mitsuba=mitsuba.__version__, drjit=drjit.__version__)
    except ImportError:
        pass
    return info


def to_markdown(rows: list[Row], info: dict[str, Any]) -> str:
    lines = [f"# synth benchmarks\n\nMachine: {info}\n", "| figure | value | unit | target | note |", "| --- | ---: | --- | --- | --- |"]
    for r in rows:
        v = r["value"]
        vs = f"{v:.3g}" if isinstance(v, float) else str(v)
        lines.append(f"| {r['name']} | {vs} | {r.get('unit', '')} | {r.get('target', '')} | {r.get('note', '')} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("bench/results"))
    p.add_argument("--only", nargs="*", default=None, help=f"sections to run (of {list(BENCHMARKS)})")
    p.add_argument("--quick", action="store_true", help="fewer samples per configuration")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.only or list(BENCHMARKS)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="synth-bench-") as tmpd:
        for name in names:
            fn = BENCHMARKS.get_method(name, key="--only")
            t0 = time.perf_counter()
            print(f"[bench] {name} ...", file=sys.stderr, flush=True)
            section = fn(Path(tmpd), args.quick)
            for r in section:
                r.setdefault("section", name)
            rows += section
            print(f"[bench] {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    info = machine_info()
    clean = [{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()} for r in rows]
    (args.out / "bench.json").write_text(json.dumps({"machine": info, "rows": clean}, indent=2) + "\n")
    md = to_markdown(clean, info)
    (args.out / "bench.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
