"""The study's units of work, each a plain function of plain data so that :func:`_map` can run it
in a worker process: a sweep, a training run, a scoring task; and :func:`_map` itself, the
package's only use of a process pool.

Reproducibility: every job sets its own torch thread count and deterministic mode
(:func:`torch_settings`) before it computes, in whatever process it runs, so a job's arithmetic
(and so its numbers) does not depend on the pool, the number of workers, the order in which jobs
finish or the machine's load; results are returned in the order of the jobs given.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from synth.errors import ConfigError
from synth.io.text import write_json

RUN_RECORD = "study_run.json"


def _map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(x) for x in items]`` on the project's one process pool
    (:func:`synth.dataset.executors.pool_map`: spawned workers that die with the parent and stop
    at once on an error), in the order of ``items`` whatever the order of completion. Each job
    fixes its own torch threads (:func:`torch_settings`), so the pool caps none."""
    from synth.dataset.executors import pool_map

    return pool_map(fn, items, workers, limits=())


def torch_settings(threads: int, deterministic: bool) -> dict[str, Any]:
    """Fix torch's intra-op threads and its deterministic mode for this process; returns what
    is in force (recorded in study.json)."""
    import torch

    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(bool(deterministic))
    return {"torch": torch.__version__, "threads": torch.get_num_threads(), "deterministic": bool(deterministic)}


def sweep_job(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    from synth.studies.domain_gap.data import sweep

    source, out, settings = job
    rec = sweep(Path(source), Path(out), settings, workers=1, progress=False)
    return {**rec, "root": str(rec["root"])}


def train_job(job: dict[str, Any]) -> dict[str, Any]:
    """One fixed-length run (``job``: ``config`` a TrainConfig dict, ``out``, ``threads``,
    ``deterministic``, ``device``). The one-cycle schedule anneals over the run's length and the
    final model is the one kept (``model_final.pth``). A finished run is not trained again."""
    out = Path(job["out"])
    if (out / RUN_RECORD).is_file() and (out / "model_final.pth").is_file():
        return json.loads((out / RUN_RECORD).read_text(encoding="utf-8"))
    env = torch_settings(job["threads"], job["deterministic"])
    from synth.train.loop import CHECKPOINT, LOG, TrainConfig, read_log, train

    tc = TrainConfig.from_dict(job["config"])
    t0 = time.perf_counter()
    res = train(tc, out, resume=(out / CHECKPOINT).is_file(), progress=False, device=job["device"])
    log = read_log(out / LOG)
    steps = [r for r in log if "loss" in r]
    window = max(1, len(steps) // 30)
    curve = [[steps[i + window - 1]["step"], sum(r["loss"] for r in steps[i:i + window]) / window]
             for i in range(0, len(steps) - window + 1, window)]
    record = {"steps": res.steps, "seed": tc.seed, "loss_curve": curve, "final_lr": steps[-1]["lr"] if steps else None,
              "peak_lr": max(r["lr"] for r in steps) if steps else None,
              "final_val": res.val, "train_seconds": round(res.seconds, 2),
              "wall_seconds": round(time.perf_counter() - t0, 2), "torch": env}
    write_json(out / RUN_RECORD, record)
    return record


def score_job(job: dict[str, Any]) -> dict[str, Any]:
    """Per-image scores of one method (``model``: a checkpoint path, or None for SGBM) on a list
    of ``tasks`` (key, dataset root, split or "all", input): ``{key: [ {metric: value}, ... ]}``
    in image order, plus the sample names. Every image of every task is scored."""
    env = torch_settings(job["threads"], job["deterministic"])
    from synth.studies.domain_gap.data import all_folders
    from synth.train.metrics import MetricAccumulator
    from synth.train.samples import load_ground_truth, parse_masks, read_split

    t0 = time.perf_counter()
    masks = parse_masks(job["masks"])
    model = None
    if job["model"] is not None:
        from synth.train.loop import load_model

        model = load_model(job["model"])[0]
    out: dict[str, Any] = {"scores": {}, "samples": {}, "torch": env}
    for key, root, split, inp in job["tasks"]:
        if model is None:
            from synth.train.evaluate import sgbm_predictor

            predict = sgbm_predictor(inp, fill=True)
        else:
            from synth.train.loop import network_predictor

            predict = network_predictor(model, inp)
        folders = all_folders(Path(root)) if split == "all" else read_split(root, split)
        if not folders:
            raise ConfigError(f"study: nothing to score in {root} ({split})")
        acc, rows = MetricAccumulator(), []
        for f in folders:
            gt = load_ground_truth(f, 0, masks)
            m = acc.add(predict(f), gt.disparity_px, gt.valid)
            rows.append({k: float(m[k]) for k in ("epe", "d1", "bad1", "bad2")} | {"n_valid": int(m["n_valid"])})
        out["scores"][key] = rows
        out["samples"][key] = [f.name for f in folders]
    out["seconds"] = round(time.perf_counter() - t0, 2)
    return out
