"""``run_study``: renders, sweeps, training, scoring and the report, in that order; each stage
skips the work whose output is complete, so an interrupted study resumes."""

from __future__ import annotations

import json
import os
import resource
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.studies.domain_gap.data import _near_z, all_folders, generate, merge_settings, read_nominal
from synth.studies.domain_gap.factors import FACTORS
from synth.studies.domain_gap.jobs import RUN_MODEL, _map, _score_job, _sweep_job, _train_job
from synth.studies.domain_gap.plan import ABLATION_NETS, INPUTS, STUDY_MODES, TABLE_RUNS, TRAIN_RUNS, StudyConfig
from synth.studies.domain_gap.report import format_table, full_mode_estimate, write_report
from synth.studies.domain_gap.statistics import CLAIMS, MeanCI, evaluate_claim, factor_verdict, mean_ci


# Load and timings
# --------------------------------------------------------------------------------------------


class LoadMonitor:
    """Samples the 1-minute load average every ``period_s`` in a thread (other users of the
    CPU show up as load beyond what the study itself uses)."""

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


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


def _ci_of(rows: Sequence[dict[str, float]], key: str) -> MeanCI:
    return mean_ci(r[key] for r in rows)


def run_study(cfg: StudyConfig, out_dir: str | Path, *, progress: bool = True,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the whole study into ``out_dir`` (each stage skips the work whose output is complete,
    so an interrupted study resumes). Returns the result written to ``out_dir/study.json`` and
    writes the report ``study.md`` with its PNG plots."""
    import platform

    import torch

    from synth.train.loop import TrainConfig

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    t_all, c_all = time.perf_counter(), _cpu_seconds()
    load_start = os.getloadavg()

    def stage(name: str) -> Callable[[], None]:
        t0, c0 = time.perf_counter(), _cpu_seconds()
        log(f"[study] {name} ...")

        def done() -> None:
            timings[name] = round(time.perf_counter() - t0, 1)
            cpu[name] = round(_cpu_seconds() - c0, 1)

        return done

    monitor = LoadMonitor()
    monitor.__enter__()
    try:
        # ---- renders ---------------------------------------------------------------------
        done = stage("render")
        renders: list[dict[str, Any]] = []
        render_roots: dict[str, Path] = {}

        def render(name: str, num: int, seed: int, overrides: dict[str, Any]) -> Path:
            key = json.dumps([seed, overrides], sort_keys=True)
            if key not in render_roots:
                rec = generate(cfg, out / "renders" / name, num, seed, overrides, progress)
                renders.append({"name": name, **rec})
                render_roots[key] = Path(rec["dataset"])
            return render_roots[key]

        source = render("source", cfg.num_source, cfg.source_seed, {})
        tnominal = render("target_nominal", cfg.num_target, cfg.target_seed, {})
        nominal = read_nominal(tnominal, near_z_m=_near_z(tnominal))
        render_points: dict[tuple[str, float], Path] = {}
        for name, strengths in cfg.factors.items():
            f = FACTORS.get_method(name, key="study.factors")
            if f.needs_render:
                for s in strengths:
                    over = f.settings(s, nominal)
                    render_points[(name, s)] = render(f"target_{name}_{s:g}", cfg.num_target, cfg.target_seed, over) if over else tnominal
        target_render_over = merge_settings((n, FACTORS.get_method(n).settings(s, nominal))
                                            for n, s in cfg.target_factors.items() if FACTORS.get_method(n).needs_render)
        ttarget = render("target_render", cfg.num_target, cfg.target_seed, target_render_over) if target_render_over else tnominal
        done()

        # ---- sweeps ----------------------------------------------------------------------
        done = stage("sweeps")
        target_settings = merge_settings([*((n, FACTORS.get_method(n).settings(s, nominal)) for n, s in cfg.target_factors.items()
                                            if not FACTORS.get_method(n).needs_render), ("target_extra", cfg.target_extra)])
        jobs = [(str(source), str(out / "domains" / "textured"), dict(cfg.textured)),
                (str(ttarget), str(out / "domains" / "target"), target_settings)]
        points: list[dict[str, Any]] = []
        for name, strengths in cfg.factors.items():
            f = FACTORS.get_method(name)
            for k, s in enumerate(strengths):
                p = {"factor": name, "strength": s, "index": k}
                if f.needs_render:
                    p |= {"dataset": str(render_points[(name, s)]), "how": "render" if render_points[(name, s)] != tnominal else "nominal",
                          "settings": f.settings(s, nominal)}
                else:
                    st = f.settings(s, nominal)
                    p |= {"settings": st, "how": "sweep" if st else "nominal"}
                    if st:
                        p["dataset"] = str(out / "ablation" / name / f"s{k}" / "v000")
                        jobs.append((str(tnominal), str(out / "ablation" / name / f"s{k}"), st))
                    else:
                        p["dataset"] = str(tnominal)
                points.append(p)
        sweeps = _map(_sweep_job, jobs, cfg.workers)
        domains = {"speckle": source, "textured": Path(sweeps[0]["dataset"]), "target": Path(sweeps[1]["dataset"])}
        for p in points:
            f = FACTORS.get_method(p["factor"])
            if f.measure is not None:
                p["measured"] = f.measure(Path(p["dataset"]))
        target_measured = {f"{FACTORS[n].measure_unit} ({n})": FACTORS[n].measure(domains["target"])
                           for n in cfg.target_factors if FACTORS[n].measure is not None}
        done()

        # ---- training --------------------------------------------------------------------
        done = stage("training")
        device = "cuda" if torch.cuda.is_available() else "cpu"
        train_jobs, job_keys = [], []
        for name in cfg.runs:
            dom, inp, _ = TRAIN_RUNS[name]
            for seed in cfg.seeds:
                tc = TrainConfig(dataset=(str(domains[dom]),), input=inp, masks=cfg.masks, steps=cfg.plateau.max_steps,
                                 val_every=cfg.plateau.val_every_steps, ckpt_every=cfg.plateau.val_every_steps,
                                 seed=seed, **cfg.train)
                train_jobs.append((tc.to_dict(), str(out / "runs" / name / f"seed{seed}"), asdict(cfg.plateau), device))
                job_keys.append((name, seed))
        train_workers = 1 if device == "cuda" else cfg.workers
        records = _map(_train_job, train_jobs, train_workers)
        training: dict[str, dict[str, Any]] = {}
        for (name, seed), rec in zip(job_keys, records):
            training.setdefault(name, {})[str(seed)] = rec
        model_path = {(n, s): str(out / "runs" / n / f"seed{s}" / RUN_MODEL) for n, s in job_keys}
        done()

        # ---- scoring ---------------------------------------------------------------------
        done = stage("scoring")
        tasks: list[tuple[str, str | None, str, str, str, str]] = []
        index: dict[tuple, int] = {}

        def task(key: tuple, method: str, mpath: str | None, inp: str, root: Path, split: str) -> None:
            if key not in index:
                index[key] = len(tasks)
                tasks.append((method, mpath, inp, str(root), split, cfg.masks))

        for name in cfg.runs:
            dom, inp, _ = TRAIN_RUNS[name]
            for seed in cfg.seeds:
                task(("src", name, seed), "net", model_path[(name, seed)], inp, domains[dom], "test")
                if name in TABLE_RUNS:
                    for ti in INPUTS:
                        task(("tgt", name, seed, ti), "net", model_path[(name, seed)], ti, domains["target"], "all")
        for dom in ("speckle", "textured"):
            for ti in INPUTS:
                task(("sgbm_src", dom, ti), "sgbm", None, ti, domains[dom], "test")
        for ti in INPUTS:
            task(("sgbm_tgt", ti), "sgbm", None, ti, domains["target"], "all")
        for p in points:
            root = Path(p["dataset"])
            for label, (name, ti) in ABLATION_NETS.items():
                for seed in cfg.seeds:
                    task(("abl", str(root), name, seed, ti), "net", model_path[(name, seed)], ti, root, "all")
            for ti in INPUTS:
                task(("abl_sgbm", str(root), ti), "sgbm", None, ti, root, "all")
        scores = _map(_score_job, tasks, 1 if device == "cuda" else cfg.workers)
        metrics = [{k: v for k, v in s.items() if k != "seconds"} for s in scores]
        S = lambda key: metrics[index[key]]  # noqa: E731
        done()

        # ---- tables ----------------------------------------------------------------------
        done = stage("report")
        source_rows = {}
        for name in cfg.runs:
            dom, inp, label = TRAIN_RUNS[name]
            per = [S(("src", name, s)) for s in cfg.seeds]
            sg = S(("sgbm_src", dom, inp))
            epe = _ci_of(per, "epe")
            source_rows[name] = {"domain": dom, "input": inp, "label": label, "epe": epe.as_dict(),
                                 "d1": _ci_of(per, "d1").as_dict(), "sgbm_epe": sg["epe"], "sgbm_d1": sg["d1"],
                                 "beats_sgbm": bool(epe.hi < sg["epe"]), "per_seed": per}
        rows = []
        cis: dict[tuple[str, str], MeanCI] = {}
        for name in TABLE_RUNS:
            for ti in INPUTS:
                per = [S(("tgt", name, s, ti)) for s in cfg.seeds]
                cis[(name, ti)] = _ci_of(per, "epe")
                rows.append({"method": cfg.train.get("model", "small"), "run": name, "train_label": TRAIN_RUNS[name][2],
                             "eval_input": ti, "epe": cis[(name, ti)].as_dict(), "d1": _ci_of(per, "d1").as_dict(),
                             "bad1": _ci_of(per, "bad1").as_dict(), "per_seed": per})
        for ti in INPUTS:
            m = S(("sgbm_tgt", ti))
            rows.append({"method": "sgbm", "run": "sgbm", "train_label": f"(no training, {ti.upper()} input)",
                         "eval_input": ti, "epe": MeanCI.exact(m["epe"]).as_dict(), "d1": MeanCI.exact(m["d1"]).as_dict(),
                         "bad1": MeanCI.exact(m["bad1"]).as_dict(), "per_seed": [m]})
        orderings = [evaluate_claim(c, cis) for c in CLAIMS]
        degradation = {}
        for name in TABLE_RUNS:
            own = TRAIN_RUNS[name][1]
            ratios = [S(("tgt", name, s, own))["epe"] / S(("src", name, s))["epe"] for s in cfg.seeds]
            degradation[name] = {"input": own, "ratio": mean_ci(ratios).as_dict()}
        for ti in INPUTS:
            degradation[f"sgbm_{ti}"] = {"input": ti, "ratio": MeanCI.exact(
                S(("sgbm_tgt", ti))["epe"] / S(("sgbm_src", "speckle", ti))["epe"]).as_dict()}
        ablation = _ablation_results(cfg, points, S)
        timings["total"] = round(time.perf_counter() - t_all, 1)
        cpu["total"] = round(_cpu_seconds() - c_all, 1)
    finally:
        monitor.__exit__(None, None, None)
    load = {"cores": os.cpu_count(), "loadavg_at_start": list(load_start), "loadavg_at_end": list(os.getloadavg()),
            "loadavg_1min_mean": float(np.mean(monitor.samples)) if monitor.samples else float("nan"),
            "loadavg_1min_max": float(np.max(monitor.samples)) if monitor.samples else float("nan"),
            "study_cpu_seconds": cpu["total"],
            "study_cores_used_mean": cpu["total"] / max(timings["total"], 1e-9)}
    load["other_load_estimate"] = max(0.0, load["loadavg_1min_mean"] - load["study_cores_used_mean"])
    result = {
        "config": _plain(asdict(cfg)),
        "nominal_camera": _plain(asdict(nominal)),
        "domains": {k: str(v) for k, v in domains.items()},
        "target_settings": {"render": target_render_over, "sweep": target_settings},
        "target_measured": target_measured,
        "num_target_samples": len(all_folders(domains["target"])),
        "renders": renders,
        "sweeps": sweeps,
        "training": training,
        "source": source_rows,
        "rows": rows,
        "orderings": orderings,
        "degradation": degradation,
        "ablation": ablation,
        "timings_s": timings,
        "cpu_s": cpu,
        "load": load,
        "device": device,
        "host": {"platform": platform.platform(), "python": platform.python_version(), "torch": torch.__version__},
        "score_seconds": float(sum(s["seconds"] for s in scores)),
        "score_images": int(sum(s["n_images"] for s in scores)),
    }
    result["full_mode_estimate"] = full_mode_estimate(result, STUDY_MODES["full"])
    (out / "study.json").write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    write_report(result, out)
    return result


def rewrite_report(out_dir: str | Path) -> dict[str, Any]:
    """Re-derive the verdicts and orderings of a finished study from the per-seed statistics in
    ``out_dir/study.json`` (pure functions of them: nothing is rendered, trained or scored again;
    the recorded timings stay those of the run) and rewrite ``study.json``, ``table.txt`` and
    ``study.md`` with its plots. For a study whose decision rules changed after it ran."""
    from synth.errors import InputFileError

    out = Path(out_dir).resolve()
    path = out / "study.json"
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no study.json (run `synth study --out {out_dir}` first)") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputFileError(f"{path}: not a study result ({e})") from None
    try:
        for a in result["ablation"].values():
            a["verdict"] = factor_verdict(a["points"])
        cis = {(r["run"], r["eval_input"]): MeanCI.from_dict(r["epe"]) for r in result["rows"] if r["run"] != "sgbm"}
        result["orderings"] = [evaluate_claim(c, cis) for c in CLAIMS]
    except (KeyError, TypeError) as e:
        raise InputFileError(f"{path}: not a complete study result (missing {e})") from None
    path.write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    write_report(result, out)
    return result


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _ablation_results(cfg: StudyConfig, points: list[dict[str, Any]], S: Callable[[tuple], dict[str, float]]) -> dict[str, Any]:
    """Per factor: EPE of each ablation network (mean ± CI over seeds) and SGBM per strength,
    the paired change against the zero strength, and the verdict (:func:`factor_verdict`)."""
    out: dict[str, Any] = {}
    for name, strengths in cfg.factors.items():
        f = FACTORS.get_method(name)
        pts = [p for p in points if p["factor"] == name]
        zero_root = pts[0]["dataset"]
        for p in pts:
            root = p["dataset"]
            for label, (run, ti) in ABLATION_NETS.items():
                per = [S(("abl", root, run, s, ti))["epe"] for s in cfg.seeds]
                zero = [S(("abl", zero_root, run, s, ti))["epe"] for s in cfg.seeds]
                p[label] = {"epe": mean_ci(per).as_dict(),
                            "d1": mean_ci(S(("abl", root, run, s, ti))["d1"] for s in cfg.seeds).as_dict(),
                            "delta": mean_ci(a - b for a, b in zip(per, zero)).as_dict()}
            for ti in INPUTS:
                p[f"SGBM {ti.upper()}"] = S(("abl_sgbm", root, ti))["epe"]
        out[name] = {"label": f.label, "unit": f.unit, "doc": f.doc, "measure_unit": f.measure_unit,
                     "points": pts, "verdict": factor_verdict(pts)}
    return out
