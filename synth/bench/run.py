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
import itertools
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

from synth.bench import Row, markdown_table

from synth.registry import Registry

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


def renders_per_camera(render_cfg: dict[str, Any]) -> tuple[int, int]:
    """(projector, ambient) renders per camera of a stored render config (meta.json's)."""
    import numpy as np

    from synth.render.compile import AMBIENT_SPECTRAL_METHODS, PROJECTOR_SPECTRAL_METHODS, SpectralInputs
    from synth.rig.spectra import WAVELENGTH_GRID_NM, camera_qe, projector_spds

    grid = np.asarray(WAVELENGTH_GRID_NM)
    spectra = SpectralInputs(grid, np.asarray(camera_qe().values), np.asarray(projector_spds().values))
    n_p = len(PROJECTOR_SPECTRAL_METHODS.get_method(render_cfg.get("projector_spectral", "exact"))(spectra))
    n_a = len(AMBIENT_SPECTRAL_METHODS.get_method(render_cfg.get("ambient_spectral", "channel"))(spectra, np.ones_like(grid)))
    return n_p, n_a


def _render_rows(label: str, res: dict[str, Any], target_s: float | None) -> list[Row]:
    rcfg = res["render"]
    n_proj, n_amb = renders_per_camera(rcfg)
    sampler = rcfg.get("projector_sampler") or rcfg.get("sampler")
    indirect = (f", interreflections {rcfg['projector_indirect_spp']} spp" if rcfg.get("projector_indirect_spp") and
                rcfg["projector_max_depth"] > 2 else "")
    note = (f"{res['resolution']}; projector {rcfg.get('projector_spectral')} {rcfg['projector_spp']} spp x {n_proj} render(s), "
            f"{sampler} sampler, {rcfg.get('projector_filter', 'nearest')} pattern filter (depth {rcfg['projector_max_depth']}"
            f"{indirect}); ambient {rcfg.get('ambient_spectral', 'channel')} {rcfg['ambient_spp']} spp x {n_amb} render(s) "
            f"(depth {rcfg['ambient_max_depth']})")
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


#: file groups of a sample folder, for the bytes table
FILE_GROUPS: dict[str, tuple[str, ...]] = {
    "projector passes (proj*.exr)": ("proj0.exr", "proj1.exr"),
    "ambient passes (amb*.exr)": ("amb0.exr", "amb1.exr"),
    "disparity (disp*.pfm, float32)": ("disp0.pfm", "disp1.pfm"),
    "PPN float (ppn*.exr)": ("ppn0.exr", "ppn1.exr"),
    "PPN 8-bit (ppn*.png)": ("ppn0.png", "ppn1.png"),
    "images (im*.png)": ("im0.png", "im1.png"),
    "raw Bayer (raw*.png, 16-bit)": ("raw0.png", "raw1.png"),
    "depth, normals, masks, calib, meta": (),
}


def sample_bytes_rows(label: str, out: Path, target_mb: float | None) -> list[Row]:
    """Megabytes per sample folder of a generated dataset (its first sample), by file group."""
    folder = sorted((out / "samples").iterdir())[0]
    sizes = {p.name: p.stat().st_size for p in folder.iterdir() if p.is_file()}
    total = sum(sizes.values())
    rows = [{"name": f"{label}: MB per sample, every file", "value": total / 1e6, "unit": "MB",
             "target": f"<= {target_mb} MB" if target_mb else "", "note": f"{len(sizes)} files in {folder.name}"}]
    seen: set[str] = set()
    for group, names in FILE_GROUPS.items():
        names = names or tuple(n for n in sizes if n not in seen)
        seen.update(names)
        rows.append({"name": f"{label}: of which {group}", "value": sum(sizes.get(n, 0) for n in names) / 1e6, "unit": "MB",
                     "note": ""})
    return rows


@BENCHMARKS.register("default")
def bench_default(tmp: Path, quick: bool) -> list[Row]:
    """render_configs/default.yaml (the demo preset)."""
    res = _generate(tmp, "default", 2 if quick else 4, "render_configs/default.yaml", [])
    return _render_rows("default.yaml", res, 5.0) + sample_bytes_rows("default.yaml", res["out"], None)


@BENCHMARKS.register("fullres")
def bench_fullres(tmp: Path, quick: bool) -> list[Row]:
    """Full resolution (1920x1200): the paper preset (seconds, memory and bytes per sample)."""
    rows = []
    res = _generate(tmp, "paper", 2 if quick else 3, "render_configs/paper.yaml", [])
    RESULTS["paper"] = res
    rows += _render_rows("paper.yaml (1920x1200)", res, 30.0)
    rows += sample_bytes_rows("paper.yaml (1920x1200)", res["out"], 60.0)
    return rows


#: The ambient levels of the noise section: each preset's own ambient/projector ratio range, and
#: daylight through a window (ratio 1-3 against the projector; the ambient pass's Monte Carlo
#: noise grows with it while the sensor's grows only as its square root).
AMBIENT_LEVELS: dict[str, tuple[str, ...]] = {
    "preset ambient": (),
    "daylight ambient": ("scene.ambient_ratio_range=[1.0,3.0]",),
}


@BENCHMARKS.register("noise")
def bench_noise_section(tmp: Path, quick: bool) -> list[Row]:
    """The noise budget per preset over 3 sampled scenes (synth.bench.noise): render noise (two
    render seeds, on the linear projector pass), the render against a converged reference (its
    bias included), the sensor's own noise (two temporal-noise seeds), their ratios, and the
    seconds per pair, each at both :data:`AMBIENT_LEVELS`."""
    from synth.bench.noise import REFERENCE_CROP_PX, REFERENCE_SPP, preset_noise

    rows: list[Row] = []
    for (preset, config, target_s), (level, overrides) in itertools.product(
            (("default.yaml", "render_configs/default.yaml", 5.0), ("paper.yaml", "render_configs/paper.yaml", 30.0)),
            AMBIENT_LEVELS.items()):
        r = preset_noise(config, scenes=3, overrides=overrides)
        label = f"{preset}, {level}"
        RESULTS[f"noise_{preset}_{level.split()[0]}"] = r
        note = (f"{r['resolution']}, 3 sampled scenes, left camera, {sum(x['pixels'] for x in r['scenes'])} modulated lit px; "
                f"{' '.join(overrides) or 'the preset ambient range'}")
        rows += [
            {"name": f"noise, {label}: render phase noise (two render seeds, linear projector pass)", "value": r["render_rms_rad"],
             "unit": "rad RMS", "note": note},
            {"name": f"noise, {label}: sensor phase noise (two temporal-noise seeds, same render)", "value": r["sensor_rms_rad"],
             "unit": "rad RMS", "note": "the camera being simulated"},
            {"name": f"noise, {label}: render / sensor", "value": r["ratio_render_to_sensor"], "unit": "x", "target": "<= 0.5",
             "note": ""},
            {"name": f"noise, {label}: render against a converged reference / one sensor realisation",
             "value": r["ratio_reference_error_to_sensor"], "unit": "x", "target": "<= 0.5",
             "note": f"reference {REFERENCE_SPP} spp, point-lookup pattern, multijitter, central crop of at most "
                     f"{REFERENCE_CROP_PX[0]}x{REFERENCE_CROP_PX[1]} px; render error {r['render_vs_reference_rms_rad']:.4f} rad RMS (noise and bias)"},
            {"name": f"noise, {label}: render noise through the camera / sensor", "value": r["ratio_through_camera_to_sensor"],
             "unit": "x", "note": f"both passes (ambient noise included) developed with the sensor's noise off: "
                                  f"{r['render_through_camera_rms_rad']:.4f} rad RMS"},
            {"name": f"noise, {label}: seconds per pair (in-process, steady)", "value": r["pair_s_steady"], "unit": "s",
             "target": f"<= {target_s} s", "note": "render + GT + camera stages, no file writing"},
        ]
    return rows


@BENCHMARKS.register("optics")
def bench_optics_section(tmp: Path, quick: bool) -> list[Row]:
    """The cost of each camera-lens effect per full-resolution pair, the projector lens's and
    the pattern filter's cost in the render, the thin-lens render against the pinhole at equal
    render noise, and the depth-defocus error against the thin-lens render (synth.bench.optics)."""
    from synth.bench.optics import EDGE_JUMP_M, EDGE_RADIUS_PX, camera_effect_costs, depth_defocus_error, \
        projector_effect_costs, thin_lens_render_cost

    rows: list[Row] = []
    c = camera_effect_costs()
    rows.append({"name": f"optics: camera stage per pair at {c['resolution']}, pinhole lens", "value": c["pinhole_s"], "unit": "s",
                 "note": "sensor + ISP + PPN, both cameras, on a rendered sample of paper.yaml"})
    for name, v in c["effects_s"].items():
        rows.append({"name": f"optics: + {name} (alone), per pair", "value": v, "unit": "s", "note": "over the pinhole"})
    rows.append({"name": "optics: + the paper.yaml lens (all of them), per pair", "value": c["preset_lens_s"], "unit": "s", "note": ""})
    p = projector_effect_costs()
    rows.append({"name": f"optics: projector pass per pair at {p['resolution']}, paper.yaml", "value": p["preset"], "unit": "s", "note": ""})
    rows.append({"name": "optics: of which the projector lens (prefiltered defocus, slide warps)", "value": p["preset"] - p["pinhole projector"],
                 "unit": "s", "note": "against a pinhole projector"})
    rows.append({"name": "optics: of which the box pattern pre-filter", "value": p["preset"] - p["nearest pattern lookup"], "unit": "s",
                 "note": "against the point lookup"})
    t = thin_lens_render_cost(spp_factor=2 if quick else 4)
    rows.append({"name": "optics: thin-lens render (defocus: render) / pinhole render + depth defocus, seconds at equal render noise",
                 "value": t["cost_ratio_at_equal_noise"], "unit": "x",
                 "note": f"default.yaml: pinhole {t['pinhole']['spp']} spp {t['pinhole']['noise_rad']:.4f} rad in {t['pinhole']['seconds']:.2f} s; "
                         f"thin lens {t['thin_lens']['spp']} spp {t['thin_lens']['noise_rad']:.4f} rad, {t['thin_lens_more']['spp']} spp "
                         f"{t['thin_lens_more']['noise_rad']:.4f} rad in {t['thin_lens_more']['seconds']:.2f} s; needs "
                         f"{t['thin_lens_spp_for_pinhole_noise']:.0f} spp (1/sqrt(spp) law) = {t['thin_lens_seconds_for_pinhole_noise']:.1f} s"})
    if not quick:
        d = depth_defocus_error()
        note = (f"{d['resolution']}, first sampled scene of default.yaml, against a {d['reference_spp']}-spp thin-lens render "
                f"(its own noise included); edges: within {EDGE_RADIUS_PX} px of a depth jump > {EDGE_JUMP_M} m "
                f"({d['edge_pixels']} of {d['lit_pixels']} lit px)")
        rows += [
            {"name": "optics: depth defocus vs thin-lens render, image error (lit px)", "value": d["image_rel_rms_lit"], "unit": "rel. RMS", "note": note},
            {"name": "optics: depth defocus vs thin-lens render, image error at depth edges", "value": d["image_rel_rms_edges"], "unit": "rel. RMS", "note": ""},
            {"name": "optics: depth defocus vs thin-lens render, image error away from edges", "value": d["image_rel_rms_away_from_edges"], "unit": "rel. RMS", "note": ""},
            {"name": "optics: depth defocus vs thin-lens render, phase error (modulated lit px)", "value": d["phase_rms_rad"], "unit": "rad RMS", "note": f"at depth edges {d['phase_rms_rad_edges']:.4f} rad"},
        ]
    return rows


@BENCHMARKS.register("sweep")
def bench_sweep_section(tmp: Path, quick: bool) -> list[Row]:
    """One sweep variant of a full-resolution pair (sensor + ISP + PPN + write), and the ratio
    of the re-render time (the paper preset, measured in this run) to it."""
    from synth.bench.sweep import bench_sweep

    r = bench_sweep(tmp / "sweep", repeats=2 if quick else 3)
    rows = [
        {"name": "sweep: one variant of a 1920x1200 pair (sensor+ISP+PPN+write, both cameras)", "value": r["variant_pair_s"], "unit": "s", "target": "<= 1.5 s", "note": ""},
        {"name": "sweep: of which sensor+ISP+PPN", "value": r["variant_pair_camera_pipeline_s"], "unit": "s", "note": "both cameras in two threads"},
        {"name": "sweep: of which writing im/raw/ppn files", "value": r["variant_pair_write_s"], "unit": "s", "note": "thread pool"},
        {"name": "sensor throughput (one camera)", "value": r["sensor_mpix_per_s"], "unit": "MPix/s", "note": "EMVA chain incl. Poisson shot noise"},
        {"name": "ISP throughput (one camera)", "value": r["isp_mpix_per_s"], "unit": "MPix/s", "note": "demosaic EA + WB/CCM + tone"},
        {"name": "numpy copy reference (float32 RGB, same size)", "value": r["copy_float32_rgb_mpix_per_s"], "unit": "MPix/s", "note": f"{r['copy_float32_rgb_gb_per_s']:.2f} GB/s"},
    ]
    if "paper" in RESULTS:
        ratio = RESULTS["paper"]["steady_s"] / r["variant_pair_s"]
        rows.append({"name": "re-render / sweep-variant time (1920x1200 pair)", "value": ratio, "unit": "x", "target": ">= 15x", "note": "paper.yaml steady state / variant"})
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
        n_proj, n_amb = renders_per_camera(rc)
        proj_rays = n_proj * rc["projector_spp"] * (2 * (rc["projector_max_depth"] - 1))
        amb_rays = n_amb * rc["ambient_spp"] * 3  # direct: camera ray, emitter shadow ray, BSDF ray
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


@BENCHMARKS.register("caustics")
def bench_caustics_section(tmp: Path, quick: bool) -> list[Row]:
    """The projector's missing caustics (synth.studies.caustics): the finite-aperture experiment
    in Mitsuba (noise of a hittable aperture through a mirror) and the size of the missing light
    in sampled scenes (default config, 20 seeds)."""
    import math

    from synth.config import load_config
    from synth.pipeline import GenerationContext
    from synth.studies.caustics import CausticStudyConfig, aperture_experiment, measure_sampled_scenes, spp_for_relative_noise

    rig = GenerationContext.build(load_config(None)).rig
    runs = aperture_experiment(rig=rig, quick=quick)
    rows: list[Row] = []
    for r in runs:
        label = {"area_disk": f"hittable disc r = {r.radius_m * 1e3:.3g} mm", "projector": "delta projector",
                 "thinlens_projector": "thin-lens projector (point per sample)"}[r.light]
        if r.light == "area_disk":
            rows.append({"name": f"caustics experiment: {label}, {r.spp} spp: mirror-lit pixels that got any light", "unit": "%",
                         "value": 100 * r.fraction_lit, "note": f"of {r.pixels} px; Poisson expectation "
                         f"{100 * (1 - math.exp(-r.spp * r.hit_probability)):.3g} % (p = {r.hit_probability:.3g} per sample); "
                         f"relative noise per pixel {r.relative_rms:.3g} (predicted {r.predicted_relative_rms:.3g}; target ~0.01, "
                         f"the shot noise at 1e4 e-); mean / closed form {r.mean_ratio:.3f}"})
        elif r.integrator == "ptracer":
            rows.append({"name": f"caustics experiment: {label} with the ptracer integrator, {r.spp} particles/px: relative noise "
                                 "per pixel", "value": r.relative_rms, "unit": "", "target": "~0.01 (shot noise at 1e4 e-)",
                         "note": f"mean / closed form {r.mean_ratio:.3f}; {r.seconds:.2f} s for {r.pixels} spot px of a 48x48 view"})
        elif r.mirror == "smooth":
            rows.append({"name": f"caustics experiment: {label}, {r.spp} spp: mirror-lit wall radiance", "value": r.mean_radiance,
                         "unit": "W m^-2 sr^-1 nm^-1", "target": "0 (no path)", "note": f"{100 * r.fraction_lit:.3g} % of {r.pixels} px lit"})
        elif r.reference != f"render@{r.spp}":
            board = "diffuse board" if r.mirror == "diffuse" else f"rough metal (GGX alpha {r.mirror.split('_')[1]})"
            rows.append({"name": f"caustics experiment: delta projector via a {board}, {r.spp} spp: relative noise per pixel",
                         "value": r.relative_rms, "unit": "", "note": f"against a {r.reference.split('@')[1]}-spp render "
                         f"(its own noise included); mean / reference {r.mean_ratio:.3f}"})
    finite = [r for r in runs if r.light == "area_disk" and r.radius_m < 0.01]
    if finite:
        rows.append({"name": f"caustics experiment: spp for 1 % noise at r = {finite[0].radius_m * 1e3:.3g} mm", "unit": "spp",
                     "value": spp_for_relative_noise(finite[0].hit_probability, 0.01), "note": "(1 - p) / (p 0.01²)"})
    cfg = CausticStudyConfig()
    res = measure_sampled_scenes(cfg)
    agg = res["aggregate"]
    n = agg["scenes"]
    note = (f"{n} scenes (seeds {cfg.first_seed}..{cfg.first_seed + n - 1}), {agg['resolution']}, {agg['projector_rays']} projector "
            f"rays; {agg['scenes_with_smooth_metal']} with a smooth metal, {agg['scenes_with_mirror_light']} with one in the "
            f"projector's light; one bounce")
    for key, what in (("share_lit_above_0.01", "lit pixels whose caustic exceeds 1 % of their direct light"),
                      ("share_lit_above_0.1", "lit pixels whose caustic exceeds 10 % of their direct light"),
                      ("energy_share", "projector light in the image that arrives via a mirror bounce"),
                      ("caustic_only_share", "unlit pixels that mirrors light above 1 % of the median, per lit pixel")):
        if key in agg["pooled"]:
            rows.append({"name": f"caustics: {what} (missing from renders)", "value": 100 * agg["pooled"][key], "unit": "%",
                         "note": f"pooled; per-scene mean {100 * agg['mean'][key]:.3g} % (in scenes with mirror light "
                                 f"{100 * agg['mean_given_mirror_light'][key]:.3g} %), max {100 * agg['max'][key]:.3g} %; {note}"})
    rows.append({"name": "caustics: seconds per scene (tracer)", "value": agg["seconds"] / n, "unit": "s", "note": ""})
    return rows


@BENCHMARKS.register("fit")
def bench_fit_section(tmp: Path, quick: bool) -> list[Row]:
    """``synth fit`` round trip at default.yaml over 5 seeds (2 with --quick): per-parameter worst and
    median errors against issue 23's targets, and the time of simulate + fit (closure on the first seed)."""
    from synth.bench.fit import round_trip, summary_rows

    return summary_rows(round_trip(tmp / "fit", list(range(2 if quick else 5)), "render_configs/default.yaml"))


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
    return markdown_table("synth benchmarks", f"Machine: {info}", rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m synth.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("bench/results"))
    p.add_argument("--only", nargs="*", default=None, help=f"sections to run (of {list(BENCHMARKS)})")
    p.add_argument("--quick", action="store_true", help="fewer samples per configuration")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.only or list(BENCHMARKS)
    for name in names:
        BENCHMARKS.get_method(name, key="--only")  # an unknown name fails before anything runs
    rows: list[Row] = []
    failed: list[str] = []
    info = machine_info()

    def write() -> str:
        # after every section: a later section that fails or is interrupted keeps the earlier figures
        clean = [{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()} for r in rows]
        from synth.io.text import json_text

        (args.out / "bench.json").write_text(json_text({"machine": info, "rows": clean, "failed_sections": failed}))
        md = to_markdown(clean, info)
        (args.out / "bench.md").write_text(md)
        return md

    with tempfile.TemporaryDirectory(prefix="synth-bench-") as tmpd:
        for name in names:
            fn = BENCHMARKS.get_method(name, key="--only")
            t0 = time.perf_counter()
            print(f"[bench] {name} ...", file=sys.stderr, flush=True)
            try:
                section = fn(Path(tmpd), args.quick)
            except Exception:
                import traceback

                traceback.print_exc()
                failed.append(name)
                print(f"[bench] {name} FAILED (the other sections go on)", file=sys.stderr, flush=True)
                continue
            for r in section:
                r.setdefault("section", name)
            rows += section
            write()
            print(f"[bench] {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    print(write())
    if failed:
        print(f"[bench] failed sections: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
