"""The study's units of work, each a plain function of plain data so that :func:`_map` can run
it in a worker process: a sweep, a training run, a scoring task; and :func:`_map` itself, the
package's only use of a process pool."""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError
from synth.studies.domain_gap.data import all_folders, sweep
from synth.studies.domain_gap.plan import PlateauConfig, plateau_reached


# Process pools (one torch thread per process)
# --------------------------------------------------------------------------------------------


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(x) for x in items]`` on ``workers`` spawned processes (in this process for 1)."""
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker) as ex:
        return list(ex.map(fn, items))


def _sweep_job(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    source, out, settings = job
    return sweep(Path(source), Path(out), settings, workers=1, progress=False)


# --------------------------------------------------------------------------------------------
# Training to a plateau
# --------------------------------------------------------------------------------------------

RUN_RECORD = "study_run.json"
RUN_MODEL = "model_study.pth"
RUN_BEST = "model_study.json"


def train_to_plateau(tc: Any, out: Path, plateau: PlateauConfig, device: str = "cpu") -> dict[str, Any]:
    """Train ``tc`` (a TrainConfig with ``steps = plateau.max_steps`` and ``val_every =
    plateau.val_every_steps``) in chunks of ``val_every`` steps (``synth train``'s resume, the
    same run as one call) until :func:`plateau_reached` or the cap. Writes ``RUN_MODEL`` (the
    checkpoint of the best in-domain validation EPE: the val split selects the model, the test
    split and the target score it) and ``RUN_RECORD``; returns the record. Resumes an
    interrupted run."""
    from synth.train.loop import CHECKPOINT, LOG, read_log, train

    out = Path(out)
    if (out / RUN_RECORD).is_file() and (out / RUN_MODEL).is_file():
        return json.loads((out / RUN_RECORD).read_text(encoding="utf-8"))
    t0 = time.perf_counter()

    def curve() -> tuple[list[int], list[float]]:
        vals = [r for r in read_log(out / LOG) if "val" in r]
        return [int(r["step"]) for r in vals], [float(r["val"]["epe"]) for r in vals]

    def keep_best() -> None:
        # the checkpoint after a chunk is at its last validation step: keep it when that is the best
        best = steps[int(np.argmin(epes))]
        if best == steps[-1]:
            tmp = out / (RUN_MODEL + ".tmp")
            shutil.copyfile(out / CHECKPOINT, tmp)
            os.replace(tmp, out / RUN_MODEL)
            (out / RUN_BEST).write_text(json.dumps({"step": best}) + "\n", encoding="utf-8")

    steps, epes = curve()
    while not (steps and (steps[-1] >= plateau.max_steps or plateau_reached(steps, epes, plateau))):
        done = steps[-1] if steps else 0
        train(tc, out, resume=(out / CHECKPOINT).is_file(), progress=False, device=device,
              stop_after=done + plateau.val_every_steps)
        steps, epes = curve()
        keep_best()
    selected = json.loads((out / RUN_BEST).read_text(encoding="utf-8"))["step"]
    if selected != steps[int(np.argmin(epes))]:
        raise ConfigError(f"study: {out}: the kept model (step {selected}) is not the best validation; delete "
                          f"{RUN_MODEL} and {RUN_BEST} and rerun this run")
    plateaued = plateau_reached(steps, epes, plateau)
    train_lines = [r for r in read_log(out / LOG) if "loss" in r]
    record = {
        "stop_step": steps[-1], "plateaued": bool(plateaued),
        "stop_reason": "plateau" if plateaued else "step cap",
        "selected_step": selected, "selected_val_epe": min(epes),
        "val_steps": steps, "val_epe": epes, "best_val_epe": min(epes), "final_val_epe": epes[-1],
        "train_seconds": float(train_lines[-1]["seconds"]) if train_lines else 0.0,
        "wall_seconds": round(time.perf_counter() - t0, 2), "seed": tc.seed,
    }
    (out / RUN_RECORD).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def _train_job(job: tuple[dict[str, Any], str, dict[str, Any], str]) -> dict[str, Any]:
    from synth.train.loop import TrainConfig

    tc, out, plateau, device = job
    return train_to_plateau(TrainConfig.from_dict(tc), Path(out), PlateauConfig(**plateau), device)


# --------------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------------

_MODELS: dict[str, Any] = {}


def score_folders(method: str, model_path: str | None, input_mode: str, folders: Sequence[Path], masks: str) -> dict[str, float]:
    """:class:`~synth.train.metrics.MetricAccumulator` result of ``sgbm`` or a trained network
    on ``folders``' stored ``input_mode`` pairs."""
    from synth.train.metrics import MetricAccumulator
    from synth.train.samples import load_ground_truth, parse_masks

    if not folders:
        raise ConfigError("study: nothing to score (no samples)")
    if method == "sgbm":
        from synth.train.evaluate import sgbm_predictor

        predict = sgbm_predictor(input_mode, fill=True)
    else:
        from synth.train.loop import load_model, network_predictor

        assert model_path is not None
        if model_path not in _MODELS:
            _MODELS[model_path] = load_model(model_path)[0]
        predict = network_predictor(_MODELS[model_path], input_mode)
    acc = MetricAccumulator()
    for f in folders:
        gt = load_ground_truth(f, 0, parse_masks(masks))
        acc.add(predict(f), gt.disparity_px, gt.valid)
    return acc.result()


def _score_job(job: tuple[str, str | None, str, str, str, str]) -> dict[str, float]:
    from synth.train.samples import read_split

    method, model_path, input_mode, root, split, masks = job
    folders = all_folders(Path(root)) if split == "all" else read_split(root, split)
    t0 = time.perf_counter()
    m = score_folders(method, model_path, input_mode, folders, masks)
    return {**m, "seconds": time.perf_counter() - t0}
