"""``run_study``: renders, sweeps, the noise budget, training, scoring, then the analysis and the
report; each stage skips the work whose output is complete, so an interrupted study resumes.

``study.json`` holds everything the report says, keyed by name (never by completion order), with
paths relative to the study folder; only ``timings`` and ``load`` (and the ``seconds`` of each
record) depend on the machine and its load. Two runs of the same mode and seeds give the same
file apart from those (``tests/test_study.py`` runs a tiny study twice).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import resource
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from synth.studies.domain_gap.data import (
    dataset_digest,
    generate,
    load_render_config,
    merge_settings,
    read_nominal,
    replicate_root,
)
from synth.studies.domain_gap.factors import FACTORS
from synth.studies.domain_gap.jobs import _map, score_job, sweep_job, torch_settings, train_job
from synth.studies.domain_gap.plan import ABLATION_NETS, INPUTS, TABLE_RUNS, TRAIN_RUNS, StudyConfig

#: Keys of study.json (at any depth) that depend on the machine or its load, not on the study.
TIMING_KEYS = ("timings", "load", "seconds", "train_seconds", "wall_seconds", "rendered_now")


class LoadMonitor:
    """Samples the 1-minute load average every ``period_s`` in a thread (other users of the CPU
    show up as load beyond what the study itself uses)."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(period_s,), daemon=True)

    def _run(self, period_s: float) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(period_s)

    def __enter__(self) -> "LoadMonitor":
        self._t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._t.join()


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (pools, generate workers)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.generic):
        return x.item()
    return x


class _Stages:
    def __init__(self, log: Callable[[str], None]) -> None:
        self.log, self.wall, self.cpu = log, {}, {}

    def start(self, name: str) -> None:
        self.log(f"[study] {name} ...")
        self._t, self._c, self._name = time.perf_counter(), _cpu_seconds(), name

    def stop(self) -> None:
        self.wall[self._name] = round(time.perf_counter() - self._t, 1)
        self.cpu[self._name] = round(_cpu_seconds() - self._c, 1)


def _renders(cfg: StudyConfig, out: Path, progress: bool) -> tuple[dict[str, Path], dict[str, Any], Any]:
    """Every Mitsuba render of the study (deduplicated by seed and overrides)."""
    roots: dict[str, Path] = {}
    records: dict[str, Any] = {}
    by_key: dict[str, str] = {}

    def render(name: str, num: int, seed: int, over: dict[str, Any]) -> None:
        key = json.dumps([num, seed, over], sort_keys=True, allow_nan=False)
        if key in by_key:
            roots[name] = roots[by_key[key]]
            records[name] = {"same_as": by_key[key], "seed": seed, "overrides": over}
            return
        rec = generate(cfg, out / "renders" / name, num, seed, over, progress)
        roots[name], records[name], by_key[key] = out / "renders" / name, rec, name

    render("source", cfg.num_source, cfg.source_seed, {})
    render("sceneflow", cfg.num_sceneflow, cfg.sceneflow_seed, dict(cfg.sceneflow_scene))
    render("target_scenes", cfg.num_target, cfg.target_seed, dict(cfg.target_scene))
    r_abl = cfg.ablation_ratio_rendered
    abl_over = {**cfg.target_scene, **cfg.ablation_render, "scene.ambient_ratio_range": [r_abl, r_abl]}
    render("ablation", cfg.num_target, cfg.target_seed, abl_over)
    nominal = read_nominal(roots["ablation"], r_abl)
    tr = merge_settings((n, FACTORS[n].settings(s, nominal)) for n, s in cfg.target_factors.items() if FACTORS[n].needs_render)
    render("target_render", cfg.num_target, cfg.target_seed, {**cfg.target_scene, **tr})
    for name, strengths in cfg.factors.items():
        if FACTORS[name].needs_render:
            for s in strengths[1:]:
                render(f"ablation_{name}_{s:g}", cfg.num_target, cfg.target_seed,
                       {**abl_over, **FACTORS[name].settings(s, nominal)})
    return roots, records, nominal


def _ablation_plan(cfg: StudyConfig, roots: dict[str, Path], nominal: Any) -> tuple[dict[str, list], dict[str, tuple]]:
    """Ablation points per factor and the sweeps they need: point name -> (source render, settings)."""
    base = FACTORS["ambient"].settings(cfg.ablation_ambient_ratio, nominal)
    # factors that scale the light (the noise factor's smaller pixel) act on the nominal point's level
    nominal = dataclasses.replace(nominal, ambient_level=base["ambient.level"])
    sweeps: dict[str, tuple[str, dict[str, Any]]] = {}
    by_key: dict[str, str] = {}
    points: dict[str, list] = {}
    for name, strengths in cfg.factors.items():
        f = FACTORS[name]
        pts = []
        for k, s in enumerate(strengths):
            src = f"ablation_{name}_{s:g}" if f.needs_render and k else "ablation"
            settings = {**base, **({} if f.needs_render else f.settings(s, nominal))}
            key = json.dumps([src, settings], sort_keys=True, allow_nan=False)
            if key not in by_key:
                by_key[key] = "nominal" if settings == base and src == "ablation" else f"{name}_s{k}"
                sweeps[by_key[key]] = (src, settings)
            pts.append({"factor": name, "strength": s, "index": k, "point": by_key[key], "render": src,
                        "settings": f.settings(s, nominal)})
        points[name] = pts
    return points, sweeps


def run_study(cfg: StudyConfig, out_dir: str | Path, *, progress: bool = True,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the whole study into ``out_dir``; returns the result written to ``study.json`` and
    writes the report ``study.md`` with its plots."""
    import torch

    from synth.studies.domain_gap.analysis import analyse
    from synth.studies.domain_gap.noise_budget import budget
    from synth.studies.domain_gap.report import write_outputs
    from synth.train.loop import TrainConfig

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    rel = lambda p: os.path.relpath(p, out)  # noqa: E731
    st = _Stages(log)
    t_all, c_all, load_start = time.perf_counter(), _cpu_seconds(), os.getloadavg()
    with LoadMonitor() as monitor:
        st.start("render")
        roots, renders, nominal = _renders(cfg, out, progress)
        st.stop()

        st.start("sweeps")
        points, abl_sweeps = _ablation_plan(cfg, roots, nominal)
        target_sweep = merge_settings([*((n, FACTORS[n].settings(s, nominal)) for n, s in cfg.target_factors.items()
                                         if not FACTORS[n].needs_render), ("target_extra", dict(cfg.target_extra))])
        jobs = {"textured": (roots["sceneflow"], out / "domains" / "textured", dict(cfg.sceneflow_develop)),
                "target": (roots["target_render"], out / "domains" / "target", target_sweep),
                **{f"ablation/{p}": (roots[src], out / "ablation" / p, st_) for p, (src, st_) in abl_sweeps.items()}}
        done = _map(sweep_job, [(str(a), str(b), c) for a, b, c in jobs.values()], cfg.workers)
        swept = {name: Path(r["root"]) for name, r in zip(jobs, done)}
        sweeps = {name: {"source": rel(jobs[name][0]), "dataset": rel(swept[name]), "settings": r["settings"],
                         "num_samples": r["num_samples"], "seconds": r["seconds"]} for name, r in zip(jobs, done)}
        domains = {"speckle": roots["source"], "textured": swept["textured"], "target_scenes": roots["target_scenes"],
                   "target": swept["target"]}
        for name, pts in points.items():
            f = FACTORS[name]
            for p in pts:
                if f.measure is not None:
                    p["measured"] = f.measure(swept[f"ablation/{p['point']}"], nominal)
        target_measured = {f"{FACTORS[n].measure_unit} ({n})": FACTORS[n].measure(domains["target"], nominal)
                           for n in cfg.target_factors if FACTORS[n].measure is not None}
        st.stop()

        st.start("noise_budget")
        def cfg_of(name: str) -> Any:
            return load_render_config(cfg, renders[name]["seed"], renders[name]["overrides"])

        budgets = {
            "speckle": budget(cfg_of("source"), {"source": {}}, cfg.noise_scenes),
            "textured": budget(cfg_of("sceneflow"), {"textured": dict(cfg.sceneflow_develop)}, cfg.noise_scenes),
            "target": budget(cfg_of("target_render"), {"target": target_sweep}, cfg.noise_scenes),
            "ablation": budget(cfg_of("ablation"), {p: s for p, (src, s) in abl_sweeps.items() if src == "ablation"},
                               cfg.noise_scenes),
        }
        st.stop()

        st.start("training")
        env = torch_settings(cfg.torch_threads, cfg.deterministic)
        device = "cuda" if torch.cuda.is_available() else "cpu"
        replicates, train_jobs, job_keys = {}, [], []
        for dom in sorted({TRAIN_RUNS[r][0] for r in cfg.runs}):
            for k, seed in enumerate(cfg.seeds):
                replicates[f"{dom}/r{k}"] = replicate_root(domains[dom], out / "replicates" / dom / f"r{k}", seed,
                                                           cfg.train_fraction)
        for run in cfg.runs:
            dom, inp, _ = TRAIN_RUNS[run]
            for k, seed in enumerate(cfg.seeds):
                tc = TrainConfig(dataset=(str(out / "replicates" / dom / f"r{k}"),), input=inp, masks=cfg.masks,
                                 steps=cfg.steps, val_every=0, ckpt_every=cfg.steps, seed=seed, **cfg.train)
                train_jobs.append({"config": tc.to_dict(), "out": str(out / "runs" / run / f"r{k}"), "device": device,
                                   "threads": cfg.torch_threads, "deterministic": cfg.deterministic})
                job_keys.append(f"{run}/r{k}")
        records = _map(train_job, train_jobs, 1 if device == "cuda" else cfg.workers)
        training = dict(zip(job_keys, records))
        st.stop()

        st.start("scoring")
        score_jobs, score_keys = [], []

        def add(model_key: str, model: str | None, tasks: list) -> None:
            score_jobs.append({"model": model, "tasks": [(k, str(r), s, i) for k, r, s, i in tasks], "masks": cfg.masks,
                               "threads": cfg.torch_threads, "deterministic": cfg.deterministic})
            score_keys.append(model_key)

        abl_roots = {p: swept[f"ablation/{p}"] for p in abl_sweeps}
        for key in job_keys:
            run = key.split("/")[0]
            dom, inp, _ = TRAIN_RUNS[run]
            tasks = [("in_domain", domains[dom], "test", inp)]
            if run in TABLE_RUNS:
                tasks += [(f"{d}/{i}", domains[d], "all", i) for d in ("target", "target_scenes") for i in INPUTS]
            for arun, ainp in ABLATION_NETS.values():
                if arun == run:
                    tasks += [(f"ablation/{p}/{ainp}", r, "all", ainp) for p, r in abl_roots.items()]
            add(key, str(out / "runs" / run / key.split("/")[1] / "model_final.pth"), tasks)
        sg = [(f"{d}/{i}", domains[d], "test", i) for d in ("speckle", "textured") for i in INPUTS]
        sg += [(f"{d}/{i}", domains[d], "all", i) for d in ("target", "target_scenes") for i in INPUTS]
        sg += [(f"ablation/{p}/{i}", r, "all", i) for p, r in abl_roots.items() for i in INPUTS]
        add("sgbm", None, sg)
        scored = _map(score_job, score_jobs, 1 if device == "cuda" else cfg.workers)
        scores = {k: s["scores"] for k, s in zip(score_keys, scored)}
        samples = {ev: names for s in scored for ev, names in s["samples"].items()}
        st.stop()

        st.start("report")
        datasets = {name: {"path": rel(root), "digest": dataset_digest(root)}
                    for name, root in {**domains, **{f"ablation/{p}": r for p, r in abl_roots.items()}}.items()}
        result: dict[str, Any] = plain({
            "config": asdict(cfg), "nominal_camera": asdict(nominal), "environment": {
                **env, "device": device, "python": platform.python_version(), "numpy": np.__version__,
                "cpu_count": os.cpu_count(), "workers": cfg.workers},
            "renders": {k: v for k, v in renders.items()}, "sweeps": sweeps, "datasets": datasets,
            "target_settings": {"render": renders["target_render"]["overrides"], "sweep": target_sweep},
            "target_measured": target_measured, "noise_budget": budgets, "replicates": replicates,
            "training": training, "ablation_points": {n: [{k: v for k, v in p.items()} for p in pts]
                                                      for n, pts in points.items()},
            "samples": samples, "scores": scores})
        result["analysis"] = plain(analyse(result))
        st.stop()
    st.wall["total"] = round(time.perf_counter() - t_all, 1)
    st.cpu["total"] = round(_cpu_seconds() - c_all, 1)
    samples_l = monitor.samples or [float("nan")]
    load = {"cores": os.cpu_count(), "loadavg_at_start": list(load_start), "loadavg_at_end": list(os.getloadavg()),
            "loadavg_1min_mean": float(np.mean(samples_l)), "loadavg_1min_max": float(np.max(samples_l)),
            "study_cpu_seconds": st.cpu["total"], "study_cores_used_mean": st.cpu["total"] / max(st.wall["total"], 1e-9)}
    load["other_load_estimate"] = max(0.0, load["loadavg_1min_mean"] - load["study_cores_used_mean"])
    result["timings"] = {"wall_s": st.wall, "cpu_s": st.cpu}
    result["load"] = load
    write_outputs(result, out)
    return result


def rewrite_report(out_dir: str | Path) -> dict[str, Any]:
    """Re-derive every figure of a finished study from the per-image scores in its study.json
    (nothing is rendered, trained or scored again) and rewrite study.json, table.txt, study.md."""
    from synth.errors import ConfigError, InputFileError
    from synth.studies.domain_gap.analysis import analyse
    from synth.studies.domain_gap.report import write_outputs

    out = Path(out_dir).resolve()
    path = out / "study.json"
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no study.json (run `synth study --out {out_dir}` first)") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputFileError(f"{path}: not a study result ({e})") from None
    try:
        result["analysis"] = plain(analyse(result))
    except (KeyError, TypeError, IndexError) as e:
        raise InputFileError(f"{path}: not a complete study result (missing {e})") from None
    write_outputs(result, out)
    return result


def strip_timing(x: Any) -> Any:
    """``x`` without the :data:`TIMING_KEYS` (for comparing two runs)."""
    if isinstance(x, dict):
        return {k: strip_timing(v) for k, v in x.items() if k not in TIMING_KEYS}
    if isinstance(x, list):
        return [strip_timing(v) for v in x]
    return x
