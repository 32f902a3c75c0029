"""A minimal, reproducible training loop for the :data:`~synth.train.models.MODELS` networks.

As the paper (§4, IGEV): AdamW and the one-cycle learning-rate schedule
(``OneCycleLR(max_lr=lr, total_steps=steps + 100, pct_start=0.01, anneal="linear")`` in IGEV's
``fetch_optimizer``; here ``total_steps = steps + max(1, steps // 100)`` so that a short run
also anneals), gradient clipping at 1.0.

Loss (:func:`disparity_loss`): smooth-L1 (Huber, β = 1 px) over the valid pixels with
``0 < d_gt < max_disp`` for a single prediction. IGEV and RAFT-Stereo train with the L1
*sequence* loss ``sum_i γ^(N-1-i) |d_i - d_gt|`` (γ = 0.9) over their iterative predictions;
a model that returns a list gets that, with ``loss="l1"`` for their exact form.

Data: every step takes ``batch`` items of one split of :class:`~synth.train.dataset.SynthStereoDataset`
with a random crop; the order depends only on ``(seed, step)`` (a seeded permutation per epoch),
so ``resume`` continues the very same run.

On disk (``out``)::

    config.json         the TrainConfig (plain data)
    log.jsonl           one JSON line per step: {"step", "loss", "lr", "seconds"}; validation lines
                        {"step", "val": {"epe", "d1", ...}, "seconds"}
    checkpoint.pth      the latest: {"model", "optimizer", "scheduler", "step", "config", "seconds"}
    model_final.pth     the same at the end of the run
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from synth.errors import ConfigError
from synth.train.config import RESUME_MAY_CHANGE, TrainConfig
from synth.train.models import MODELS, final_prediction

CHECKPOINT = "checkpoint.pth"
FINAL = "model_final.pth"
LOG = "log.jsonl"
CONFIG = "config.json"

#: Per-pixel losses: name -> f(pred, gt) (elementwise, px).
PIXEL_LOSSES: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "smooth_l1": lambda p, g: F.smooth_l1_loss(p, g, reduction="none", beta=1.0),
    "l1": lambda p, g: (p - g).abs(),
}


# --------------------------------------------------------------------------------------------
# Loss, data order, model building
# --------------------------------------------------------------------------------------------


def disparity_loss(out: torch.Tensor | Sequence[torch.Tensor], disp: torch.Tensor, valid: torch.Tensor,
                   max_disp: float, kind: str = "smooth_l1", gamma: float = 0.9) -> torch.Tensor:
    """Mean per-pixel loss over valid pixels with ``0 < d_gt < max_disp``.

    Parameters
    ----------
    out
        [B, 1, H, W] prediction, or a list of them (sequence loss, weights γ^(N-1-i), as
        RAFT-Stereo / IGEV).
    disp, valid
        [B, 1, H, W] GT disparity (px) and [B, H, W] validity as the dataset returns them.
    """
    mask = (valid[:, None] > 0.5) & (disp > 0) & (disp < max_disp)
    n = mask.sum().clamp(min=1)
    f = PIXEL_LOSSES[kind]
    preds = list(out) if isinstance(out, (list, tuple)) else [out]
    total = disp.new_zeros(())
    for i, p in enumerate(preds):
        w = gamma ** (len(preds) - 1 - i)
        total = total + w * (f(p, disp) * mask).sum() / n
    return total


def schedule_steps(steps: int) -> int:
    """The one-cycle schedule's length for a run of ``steps`` (the lr ends near 0)."""
    return steps + max(1, steps // 100)


def batch_indices(step: int, batch: int, num_items: int, seed: int) -> list[tuple[int, int]]:
    """(epoch, item) pairs of a step: item ``p = step * batch + b`` of an endless sequence of
    per-epoch permutations seeded by ``(seed, epoch)``. Depends only on its arguments."""
    out = []
    for p in range(step * batch, (step + 1) * batch):
        epoch, k = divmod(p, num_items)
        perm = np.random.default_rng(np.random.SeedSequence([int(seed), 7, epoch])).permutation(num_items)
        out.append((epoch, int(perm[k])))
    return out


def dataset_max_disp(roots: Sequence[str | Path], split: str) -> int:
    """The largest calib.txt ``ndisp`` over a split's samples."""
    from synth.io import read_calib
    from synth.train.samples import dataset_roots, read_split

    best = 0
    for r in dataset_roots(list(roots)):
        for folder in read_split(r, split):
            best = max(best, int(read_calib(folder / "calib.txt")["ndisp"]))
    if best <= 0:
        raise ConfigError(f"no calib.txt ndisp found in split {split!r} of {list(roots)}")
    return best


def build_model(name: str, max_disp: int, model_kwargs: dict[str, Any] | None = None) -> nn.Module:
    """The network ``name`` of :data:`MODELS`; keyword arguments it cannot take (or values it
    refuses) are a :class:`ConfigError` naming ``--model-kwargs``."""
    kwargs = dict(model_kwargs or {})
    factory = MODELS.get_method(name, key="model")
    try:
        return factory(max_disp=int(max_disp), **kwargs)
    except TypeError as exc:
        if "keyword argument" not in str(exc):
            raise  # a bug inside the model, not the user's arguments
        raise ConfigError(f"--model-kwargs {json.dumps(kwargs)}: model {name!r} does not take them ({exc})") from None
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"--model-kwargs {json.dumps(kwargs)}: model {name!r} refuses them ({exc})") from None


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """A checkpoint written by :func:`train`, loaded with ``weights_only=True`` (tensors and plain
    data only: a checkpoint cannot run code); a missing, truncated or foreign file is an
    :class:`~synth.errors.InputFileError` naming it."""
    from synth.errors import InputFileError

    p = Path(path)
    if p.is_dir():
        raise InputFileError(f"{p}: is a folder, expected a checkpoint file")
    if not p.exists():
        raise InputFileError(f"{p}: no such checkpoint")
    try:
        ckpt = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch/pickle raise many types for a damaged file
        raise InputFileError(f"{p}: not a readable checkpoint ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:160]})") from None
    if not isinstance(ckpt, dict) or not {"model", "config", "step"} <= set(ckpt):
        raise InputFileError(f"{p}: not a synth training checkpoint (no model/config/step)")
    return ckpt


def load_model(path: str | Path, map_location: str = "cpu") -> tuple[nn.Module, TrainConfig, dict[str, Any]]:
    """Rebuild a model from a checkpoint: ``(model in eval mode, its TrainConfig, the checkpoint)``."""
    ckpt = load_checkpoint(path, map_location)
    cfg = TrainConfig.from_dict(ckpt["config"])
    model = build_model(cfg.model, ckpt["max_disp"], cfg.model_kwargs)
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, cfg, ckpt


def network_predictor(model: nn.Module, input_mode: str, device: str | None = None) -> Callable[[Path], np.ndarray]:
    """``predict(sample_folder) -> float32 [H, W]`` for :func:`synth.train.evaluate.evaluate_split`:
    the model on the sample's stored ``rgb`` or ``ppn`` pair at full resolution (on the model's
    own device unless ``device`` is given)."""
    from synth.train.samples import load_stored_pair

    if device is None:
        device = str(next(model.parameters()).device)

    def predict(folder: Path) -> np.ndarray:
        left, right = load_stored_pair(folder, input_mode)
        def t(a):
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).permute(2, 0, 1)[None].to(device)
        was_training = model.training
        model.eval()
        with torch.no_grad():
            d = final_prediction(model(t(left), t(right)))[0, 0].float().cpu().numpy()
        model.train(was_training)
        return d

    return predict


def evaluate_model(model: nn.Module, dataset: str | Path, split: str, input_mode: str, masks: str,
                   max_samples: int | None = None) -> dict[str, float]:
    """Aggregate metrics (:class:`~synth.train.metrics.MetricAccumulator`) of a model on a split."""
    from synth.train.metrics import MetricAccumulator
    from synth.train.samples import load_ground_truth, parse_masks, read_split

    acc = MetricAccumulator()
    predict = network_predictor(model, input_mode)
    folders = read_split(dataset, split)
    if not folders:
        raise ConfigError(f"split {split!r} of {dataset} is empty")
    for folder in folders[:max_samples]:
        gt = load_ground_truth(folder, 0, parse_masks(masks))
        acc.add(predict(folder), gt.disparity_px, gt.valid)
    return acc.result()


# --------------------------------------------------------------------------------------------
# Checkpoints and the log
# --------------------------------------------------------------------------------------------


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def read_log(path: str | Path) -> list[dict[str, Any]]:
    p = Path(path)
    if not p.is_file():
        return []
    return [json.loads(line) for line in p.read_text(encoding="utf-8").splitlines() if line.strip()]


def _truncate_log(path: Path, step: int) -> None:
    """Keep the log lines up to the checkpoint's ``step`` (a resumed run rewrites the rest); a
    line that is not JSON (a write cut by a kill) ends what is kept."""
    keep = []
    text = path.read_text(encoding="utf-8", errors="replace") if path.is_file() else ""
    for line in text.splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            break
        if isinstance(r, dict) and isinstance(r.get("step"), int) and r["step"] <= step:
            keep.append(r)
    path.write_text("".join(json.dumps(r) + "\n" for r in keep), encoding="utf-8")


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    final_loss: float
    val: dict[str, float] | None
    seconds: float
    checkpoint: Path


def train(cfg: TrainConfig, out_dir: str | Path, *, resume: bool = False, progress: bool = True,
          device: str = "cpu", stop_after: int | None = None) -> TrainResult:
    """Train ``cfg`` into ``out_dir`` (see the module docstring for the files).

    ``resume``: continue from ``out_dir/checkpoint.pth``. Its config must equal ``cfg`` except
    in :data:`RESUME_MAY_CHANGE`; the continued run is the same run (batch order, augmentation
    and schedule are functions of the step). A new ``steps`` continues the run to that length
    with the schedule of a run of that length. Without ``resume`` an existing checkpoint is an
    error. The data is opened before ``out_dir`` is created, and a run that fails before its
    first checkpoint removes the folder it created. Ctrl-C saves a checkpoint at the step
    reached, so ``resume`` continues from there.
    """
    import shutil

    from synth.io.atomic import make_parents
    from synth.train.augment import AugmentConfig
    from synth.train.dataset import SynthStereoDataset

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is a file, expected a run folder")
    ckpt_path = out / CHECKPOINT
    ckpt = None
    if ckpt_path.exists():
        if not resume:
            raise ConfigError(f"--out {out}: holds a checkpoint; pass --resume to continue it or choose a new folder")
        ckpt = load_checkpoint(ckpt_path, device)
        stored = TrainConfig.from_dict(ckpt["config"])
        mine, theirs = cfg.to_dict(), stored.to_dict()
        diff = sorted(k for k, v in mine.items() if theirs.get(k) != v and k not in RESUME_MAY_CHANGE)
        if diff:
            raise ConfigError(f"--resume: the config differs from the checkpoint's in {diff}")
        if cfg.steps < int(ckpt["step"]):
            raise ConfigError(f"--steps {cfg.steps}: the run in {out} is already at step {int(ckpt['step'])}")
    elif resume:
        raise ConfigError(f"--resume: no {CHECKPOINT} in {out}")

    ds = SynthStereoDataset(list(cfg.dataset), cfg.split, cfg.input, masks=cfg.masks,
                            augment=AugmentConfig(crop_hw=cfg.crop_hw), seed=cfg.seed)
    max_disp = cfg.max_disp or (ckpt["max_disp"] if ckpt else dataset_max_disp(cfg.dataset, cfg.split))
    torch.manual_seed(cfg.seed)
    model = build_model(cfg.model, max_disp, cfg.model_kwargs).to(device)
    created = make_parents(out, "--out", out)
    try:
        return _run_training(cfg, out, ckpt, ds, model, int(max_disp), progress, device, stop_after)
    except BaseException:
        if created and not ckpt_path.exists():  # nothing to resume: leave nothing behind
            shutil.rmtree(out, ignore_errors=True)
            for d in reversed(created[:-1]):
                try:
                    d.rmdir()
                except OSError:
                    break
        raise


def _run_training(cfg: TrainConfig, out: Path, ckpt: dict[str, Any] | None, ds, model: nn.Module, max_disp: int,
                  progress: bool, device: str, stop_after: int | None) -> TrainResult:
    from tqdm import tqdm

    ckpt_path = out / CHECKPOINT
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, eps=1e-8)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=schedule_steps(cfg.steps), pct_start=cfg.pct_start,
                                                cycle_momentum=False, anneal_strategy="linear")
    step, seconds0 = 0, 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step, seconds0 = int(ckpt["step"]), float(ckpt["seconds"])
        stored_steps = int(ckpt["config"]["steps"])
        if stored_steps == cfg.steps:
            sched.load_state_dict(ckpt["scheduler"])
        else:  # a longer (or shorter) run: the schedule of that length, at the step reached
            sched = torch.optim.lr_scheduler.OneCycleLR(
                opt, cfg.lr, total_steps=schedule_steps(cfg.steps), pct_start=cfg.pct_start, cycle_momentum=False,
                anneal_strategy="linear", last_epoch=step - 1)
    (out / CONFIG).write_text(json.dumps(cfg.to_dict(), indent=2) + "\n", encoding="utf-8")
    log_path = out / LOG
    if ckpt is not None:
        _truncate_log(log_path, step)
    elif log_path.exists():
        log_path.unlink()

    def snapshot(s: int, secs: float) -> dict[str, Any]:
        return {"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "step": s, "config": cfg.to_dict(), "max_disp": int(max_disp), "seconds": secs}

    val_root = cfg.val_dataset or cfg.dataset[0]

    def validate(s: int, secs: float) -> dict[str, float]:
        from synth.train.samples import read_split

        done = [r["val"] for r in read_log(log_path) if r.get("step") == s and "val" in r]
        if done:  # validated at this step before (a resumed run that had finished): once only
            return done[-1]
        if not read_split(val_root, cfg.val_split):
            return {}
        m = evaluate_model(model, val_root, cfg.val_split, cfg.input, cfg.masks, cfg.val_max_samples)
        with log_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps({"step": s, "val": m, "seconds": round(secs, 3)}) + "\n")
        return m

    model.train()
    t0 = time.perf_counter()
    loss_v = float("nan")
    val: dict[str, float] | None = None
    saved_step = step
    with tqdm(total=cfg.steps, initial=step, desc=f"train {cfg.model}/{cfg.input}", unit="step",
              disable=not progress, file=sys.stderr) as bar, log_path.open("a", encoding="utf-8") as log:
        end = cfg.steps if stop_after is None else min(cfg.steps, int(stop_after))
        try:
            while step < end:
                items = []
                for epoch, idx in batch_indices(step, cfg.batch, len(ds), cfg.seed):
                    ds.set_epoch(epoch)
                    items.append(ds[idx])
                img1 = torch.stack([it[1] for it in items]).to(device)
                img2 = torch.stack([it[2] for it in items]).to(device)
                disp = torch.stack([it[3] for it in items]).to(device)
                valid = torch.stack([it[4] for it in items]).to(device)
                outp = model(img1, img2)
                loss = disparity_loss(outp, disp, valid, max_disp, cfg.loss, cfg.seq_gamma)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.clip_grad > 0:
                    nn.utils.clip_grad_norm_(model.parameters(), cfg.clip_grad)
                lr = opt.param_groups[0]["lr"]
                opt.step()
                sched.step()
                step += 1
                loss_v = float(loss.detach())
                secs = seconds0 + time.perf_counter() - t0
                log.write(json.dumps({"step": step, "loss": loss_v, "lr": lr, "seconds": round(secs, 3)}) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{loss_v:.3f}", lr=f"{lr:.2e}")
                bar.update(1)
                if step % cfg.ckpt_every == 0 or step == cfg.steps:
                    _atomic_save(snapshot(step, secs), ckpt_path)
                    saved_step = step
                if cfg.val_every and step % cfg.val_every == 0 and step < cfg.steps:
                    log.flush()
                    val = validate(step, secs)
                    bar.set_postfix(loss=f"{loss_v:.3f}", val_epe=f"{val.get('epe', math.nan):.2f}")
        except KeyboardInterrupt:
            if step > saved_step:  # keep what was trained: --resume continues from this step
                log.flush()
                _atomic_save(snapshot(step, seconds0 + time.perf_counter() - t0), ckpt_path)
            raise
    secs = seconds0 + time.perf_counter() - t0
    final = snapshot(step, secs)
    _atomic_save(final, ckpt_path)
    if step < cfg.steps:  # stopped early: no final model, no end-of-run validation
        return TrainResult(out, step, loss_v, None, secs, ckpt_path)
    _atomic_save(final, out / FINAL)
    val = validate(step, secs) or None
    return TrainResult(out, step, loss_v, val, secs, out / FINAL)
