"""The study's settings: :class:`StudyConfig`, the presets :data:`STUDY_MODES` (``--mode``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from synth.errors import ConfigError
from synth.studies.domain_gap.factors import FACTORS


RENDER_CONFIGS = Path(__file__).resolve().parents[3] / "render_configs"

#: Training runs: name -> (source domain, input, label in the table).
TRAIN_RUNS: dict[str, tuple[str, str, str]] = {
    "textured_rgb": ("textured", "rgb", "textured (SceneFlow)"),
    "textured_ppn": ("textured", "ppn", "textured+PPN (SceneFlow+PPN)"),
    "speckle_ppn": ("speckle", "ppn", "speckle+PPN"),
    "speckle_rgb": ("speckle", "rgb", "speckle (RGB)"),
}
TABLE_RUNS = ("textured_rgb", "textured_ppn", "speckle_ppn")
# --------------------------------------------------------------------------------------------
# Plateau criterion
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlateauConfig:
    """When a run stops: the in-domain validation EPE is measured every ``val_every_steps``;
    the run has plateaued when the best EPE of the last ``window_evals`` validations improves
    on the best before them by less than ``min_rel_improvement`` (relative), once at least
    ``min_steps`` steps are done. ``max_steps`` caps the run (and sets the one-cycle schedule's
    length, so the learning rate anneals to ~0 at the cap)."""

    val_every_steps: int = 100
    window_evals: int = 3
    min_rel_improvement: float = 0.02
    min_steps: int = 300
    max_steps: int = 1200

    def __post_init__(self) -> None:
        for name in ("val_every_steps", "window_evals", "max_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"study.plateau.{name}: must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.min_rel_improvement < 1.0:
            raise ConfigError(f"study.plateau.min_rel_improvement: must lie in [0, 1), got {self.min_rel_improvement}")
        if self.max_steps % self.val_every_steps:
            raise ConfigError(f"study.plateau.max_steps: must be a multiple of val_every_steps "
                              f"({self.val_every_steps}), got {self.max_steps}")


def plateau_reached(steps: Sequence[int], epes: Sequence[float], cfg: PlateauConfig) -> bool:
    """Whether the validation curve ``(steps, epes)`` has plateaued under ``cfg``.

    >>> cfg = PlateauConfig(window_evals=2, min_rel_improvement=0.05, min_steps=0)
    >>> plateau_reached([1, 2, 3, 4], [4.0, 3.0, 2.99, 2.98], cfg)   # (3.0 - 2.98) / 3.0 < 5 %
    True
    >>> plateau_reached([1, 2, 3, 4], [4.0, 3.0, 2.5, 2.4], cfg)
    False
    """
    if len(epes) <= cfg.window_evals or not steps or steps[-1] < cfg.min_steps:
        return False
    before = min(epes[: -cfg.window_evals])
    now = min(epes)
    if not math.isfinite(before) or before <= 0:
        return False
    return (before - now) / before < cfg.min_rel_improvement



#: The ablation's two networks: label -> (run, input it is scored on).
ABLATION_NETS = {"RGB-trained": ("speckle_rgb", "rgb"), "PPN-trained": ("speckle_ppn", "ppn")}
INPUTS = ("rgb", "ppn")

# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyConfig:
    """The study's settings (presets: :data:`STUDY_MODES`).

    Attributes
    ----------
    generate_config
        ``synth generate`` YAML of every render (relative paths: to ``render_configs/``); it
        defines the nominal camera and projector.
    generate_overrides
        Extra ``--set KEY=VALUE`` for every render.
    num_source, num_target, source_seed, target_seed
        Samples and dataset seeds (different seeds: unseen target scenes).
    seeds
        Training seeds of every run (weights, batch order, augmentation); at least 2 for an
        interval, 3 for the study's claims.
    textured
        Sweep settings of the textured source domain (the SceneFlow analogue).
    target_factors, target_extra
        The real-like target: factor -> strength (:data:`FACTORS`) plus extra sweep keys; a
        render factor (``projector_gamma``) selects the target's render.
    factors
        Ablation: factor -> strengths, the first being the zero (the factor absent).
    train
        :class:`~synth.train.loop.TrainConfig` fields shared by every run (crop_hw, batch, lr,
        model, ...); ``steps``, ``val_every`` and ``seed`` come from ``plateau`` and ``seeds``.
    plateau
        The stopping rule (:class:`PlateauConfig`).
    masks
        Masks of training and scoring.
    workers
        Processes of ``synth generate``, sweeps, training (one torch thread each) and scoring.
    """

    generate_config: str = "study_quick.yaml"
    generate_overrides: tuple[str, ...] = ()
    num_source: int = 60
    num_target: int = 16
    source_seed: int = 100
    target_seed: int = 200
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    textured: dict[str, Any] = field(default_factory=lambda: {"projector.gain": 0.0, "ambient.level": 10.0})
    target_factors: dict[str, float] = field(default_factory=lambda: {
        "projector_gamma": 2.2, "defocus": 1.0, "chromatic_aberration": 0.6, "dlp_imbalance": 2.0,
        "rectification": 0.6, "isp_rendering": 2.0})
    target_extra: dict[str, Any] = field(default_factory=lambda: {"camera.wb_illuminant": "ambient"})
    factors: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "ambient": (0.0, 1.0, 4.0, 16.0),
        "crosstalk": (0.0, 0.1, 0.2, 0.4),
        "white_balance": (0.0, 0.2, 0.5, 1.0),
        "isp_rendering": (0.0, 1.0, 2.0),
        "defocus": (0.0, 0.5, 1.0, 1.8),
        "chromatic_aberration": (0.0, 0.3, 0.6, 1.2),
        "projector_gamma": (1.0, 1.6, 2.2),
        "dlp_imbalance": (0.0, 1.0, 2.0, 4.0),
        "rectification": (0.0, 0.3, 0.6, 1.2),
        "noise": (0.0, 1.0, 4.0, 12.0, 48.0),
    })
    train: dict[str, Any] = field(default_factory=lambda: {"crop_hw": (64, 128), "batch": 4, "lr": 1e-3})
    plateau: PlateauConfig = field(default_factory=PlateauConfig)
    runs: tuple[str, ...] = tuple(TRAIN_RUNS)
    masks: str = "nocc+lit"
    workers: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.plateau, dict):
            object.__setattr__(self, "plateau", PlateauConfig(**self.plateau))
        object.__setattr__(self, "factors", {k: tuple(float(x) for x in v) for k, v in self.factors.items()})
        for r in self.runs:
            if r not in TRAIN_RUNS:
                raise ConfigError(f"study.runs: unknown run {r!r} (choose from {', '.join(TRAIN_RUNS)})")
        missing = [r for r in (*TABLE_RUNS, *(run for run, _ in ABLATION_NETS.values())) if r not in self.runs]
        if missing:
            raise ConfigError(f"study.runs: the table and the ablation need {sorted(set(missing))}")
        if self.num_source < 5 or self.num_target < 1:
            raise ConfigError(f"study: num_source must be >= 5 (train, val and test), num_target >= 1; got "
                              f"{self.num_source}, {self.num_target}")
        if self.source_seed == self.target_seed:
            raise ConfigError("study: target_seed must differ from source_seed (unseen scenes)")
        if len(self.seeds) < 2 or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"study.seeds: need at least 2 distinct seeds for an interval, got {list(self.seeds)}")
        if self.workers < 1:
            raise ConfigError(f"study.workers: must be >= 1, got {self.workers}")
        for name, strengths in {**self.factors, **{k: (v,) for k, v in self.target_factors.items()}}.items():
            FACTORS.get_method(name, key="study.factors")
            if not strengths:
                raise ConfigError(f"study.factors.{name}: give at least the zero strength")
        for name, strengths in self.factors.items():
            if len(strengths) < 2:
                raise ConfigError(f"study.factors.{name}: need the zero and at least one strength, got {list(strengths)}")
        forbidden = {"steps", "val_every", "seed", "dataset", "input", "masks"} & set(self.train)
        if forbidden:
            raise ConfigError(f"study.train: {sorted(forbidden)} are set by the study (plateau, seeds, runs)")


#: Presets of ``synth study --mode``. quick: this 2-core CPU machine, <= 30 min; full: a GPU node.
STUDY_MODES: dict[str, StudyConfig] = {
    "quick": StudyConfig(),
    "full": StudyConfig(
        generate_config="study_full.yaml", num_source=2000, num_target=200, seeds=(0, 1, 2, 3, 4),
        # strengths in px scale with the 6x larger image (960x600 instead of 160x100)
        target_factors={"projector_gamma": 2.2, "defocus": 6.0, "chromatic_aberration": 3.6, "dlp_imbalance": 2.0,
                        "rectification": 3.6, "isp_rendering": 2.0},
        factors={
            "ambient": (0.0, 1.0, 4.0, 16.0), "crosstalk": (0.0, 0.1, 0.2, 0.4),
            "white_balance": (0.0, 0.2, 0.5, 1.0), "isp_rendering": (0.0, 1.0, 2.0),
            "defocus": (0.0, 3.0, 6.0, 11.0), "chromatic_aberration": (0.0, 1.8, 3.6, 7.2),
            "projector_gamma": (1.0, 1.6, 2.2), "dlp_imbalance": (0.0, 1.0, 2.0, 4.0),
            "rectification": (0.0, 1.8, 3.6, 7.2), "noise": (0.0, 1.0, 2.0, 4.0)},
        train={"crop_hw": (256, 512), "batch": 8, "lr": 2e-4, "model_kwargs": {"channels": 64, "agg_channels": 64}},
        plateau=PlateauConfig(val_every_steps=2000, window_evals=3, min_rel_improvement=0.01, min_steps=10000,
                              max_steps=60000),
    ),
}


def study_config(mode: str, **overrides: Any) -> StudyConfig:
    """A preset of :data:`STUDY_MODES` with field overrides (``train``, ``factors`` and
    ``plateau`` fields are merged into the preset's, not replaced)."""
    if mode not in STUDY_MODES:
        raise ConfigError(f"--mode: {mode!r} is not one of {', '.join(STUDY_MODES)}")
    base = STUDY_MODES[mode]
    if "train" in overrides:
        overrides["train"] = {**base.train, **overrides["train"]}
    if "plateau" in overrides and isinstance(overrides["plateau"], dict):
        overrides["plateau"] = replace(base.plateau, **overrides["plateau"])
    return replace(base, **overrides)
