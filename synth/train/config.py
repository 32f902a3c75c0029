"""The config of one training run (:class:`TrainConfig`), importable without torch (the CLI's
``synth train --help`` reads its defaults). The model and the loss are names checked against
:data:`synth.train.models.MODELS` and :data:`synth.train.loop.PIXEL_LOSSES` when a config is built.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from synth.config_base import lookup_registry
from synth.errors import ConfigError

__all__ = ["RESUME_MAY_CHANGE", "TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Everything one run depends on (stored in every checkpoint).

    Attributes
    ----------
    dataset
        Dataset roots (or sweep folders) of the training split.
    split, input, masks
        As :class:`~synth.train.dataset.SynthStereoDataset` (``input``: ``rgb`` or ``ppn``).
    crop_hw
        Random crop (height, width), px.
    batch, steps, lr, weight_decay, pct_start
        AdamW + one-cycle (IGEV: lr 2e-4, weight decay 1e-5, pct_start 0.01).
    model, model_kwargs
        A key of :data:`MODELS` and its keyword arguments; ``max_disp`` None = the largest
        ``ndisp`` of the training samples' calib.txt.
    loss, seq_gamma
        A key of :data:`PIXEL_LOSSES`; γ of the sequence loss for list outputs.
    val_every, val_dataset, val_split, val_max_samples
        Validate every K steps (0 = only at the end) on ``val_dataset`` (default: the first
        training root) with the metrics of :mod:`synth.train.metrics` on ``masks``.
    ckpt_every
        Write ``checkpoint.pth`` every K steps (and always at the end).
    seed
        Model initialisation, batch order and augmentation streams.
    """

    dataset: tuple[str, ...]
    split: str = "train"
    input: str = "rgb"
    masks: str = "nocc+lit"
    crop_hw: tuple[int, int] = (96, 160)
    batch: int = 4
    steps: int = 1000
    lr: float = 2e-4
    weight_decay: float = 1e-5
    pct_start: float = 0.01
    model: str = "small"
    model_kwargs: dict[str, Any] = field(default_factory=dict)
    max_disp: int | None = None
    loss: str = "smooth_l1"
    seq_gamma: float = 0.9
    clip_grad: float = 1.0
    val_every: int = 0
    val_dataset: str | None = None
    val_split: str = "val"
    val_max_samples: int | None = None
    ckpt_every: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.dataset, (str, Path)):
            object.__setattr__(self, "dataset", (str(self.dataset),))
        object.__setattr__(self, "dataset", tuple(str(d) for d in self.dataset))
        object.__setattr__(self, "crop_hw", tuple(int(v) for v in self.crop_hw))
        lookup_registry("synth.train.models:MODELS").get_method(self.model, key="model")
        losses = lookup_registry("synth.train.loop:PIXEL_LOSSES")
        if self.loss not in losses:
            raise ConfigError(f"loss: {self.loss!r} is not one of {', '.join(losses)}")
        for name in ("batch", "steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"lr: must be > 0, got {self.lr}")
        if len(self.crop_hw) != 2 or min(self.crop_hw) < 8:
            raise ConfigError(f"crop: expected H W >= 8, got {self.crop_hw}")
        if not 0 < self.pct_start < 1:
            raise ConfigError(f"pct_start: must lie in (0, 1), got {self.pct_start}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dataset"], d["crop_hw"] = list(self.dataset), list(self.crop_hw)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        if not isinstance(data, dict):
            raise ConfigError(f"train config: expected a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"train config: unknown keys {unknown}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"train config: {exc}") from None


#: TrainConfig fields a resumed run may change: they do not alter the trajectory up to the
#: checkpoint (``steps`` makes the schedule the one of a run of the new length from there on).
RESUME_MAY_CHANGE = ("steps", "val_every", "ckpt_every")
