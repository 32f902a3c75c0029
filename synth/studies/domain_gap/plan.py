"""The study's settings: :class:`StudyConfig` and the presets :data:`STUDY_MODES` (``--mode``).

Domains (each a render of its own sampler, then a sweep of its camera)::

    speckle        the source: the nominal sampler, camera and projector (render config)
    textured       the SceneFlow analogue: its own scenes (another layout and depth range, texture
                   on every surface), the projector off (:attr:`StudyConfig.sceneflow_scene`,
                   :attr:`StudyConfig.sceneflow_develop`)
    target_scenes  the cross-scene target's scenes seen by the source's camera and projector
                   (:attr:`StudyConfig.target_scene`): the scene shift alone
    target         the same scenes through the target's devices (:attr:`StudyConfig.target_factors`):
                   the scene shift and the device shift
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from synth.errors import ConfigError
from synth.studies.domain_gap.factors import FACTORS
from synth.studies.domain_gap.statistics import StatsSettings

#: Training runs: name -> (training domain, input, label in the table).
TRAIN_RUNS: dict[str, tuple[str, str, str]] = {
    "textured_rgb": ("textured", "rgb", "SceneFlow analogue (RGB)"),
    "textured_ppn": ("textured", "ppn", "SceneFlow analogue + PPN"),
    "speckle_ppn": ("speckle", "ppn", "speckle + PPN"),
    "speckle_rgb": ("speckle", "rgb", "speckle (RGB)"),
}
TABLE_RUNS = ("textured_rgb", "textured_ppn", "speckle_ppn")
#: The ablation's two networks: label -> (run, input it is scored on).
ABLATION_NETS = {"RGB-trained": ("speckle_rgb", "rgb"), "PPN-trained": ("speckle_ppn", "ppn")}
INPUTS = ("rgb", "ppn")
#: Per-image metrics stored for every model on every evaluation image.
METRICS = ("epe", "d1", "bad1", "bad2")


def _quick_factors() -> dict[str, tuple[float, ...]]:
    return {
        "ambient": (0.0, 0.1, 0.25, 0.5),
        "crosstalk": (0.0, 0.1, 0.2, 0.4),
        "white_balance": (0.0, 1.0, 2.0, 3.0),
        "isp_rendering": (0.0, 1.0, 2.0),
        "defocus": (0.0, 0.5, 1.0, 1.8),
        "chromatic_aberration": (0.0, 0.3, 0.6, 1.2),
        "projector_gamma": (1.0, 2.2),
        "dlp_imbalance": (0.0, 2.0, 4.0),
        "rectification": (0.0, 0.3, 0.6, 3.0, 8.0),
        "noise": (1.0, 2.0, 4.0),
    }


@dataclass(frozen=True)
class StudyConfig:
    """The study's settings (presets: :data:`STUDY_MODES`).

    Attributes
    ----------
    generate_config, generate_overrides
        ``synth generate`` YAML of every render (relative paths: to ``render_configs/``; it
        defines the source sampler and the nominal camera and projector) and extra ``--set``.
    num_source, num_sceneflow, num_target
        Samples of the source, of the SceneFlow analogue and of the target's scenes.
    source_seed, sceneflow_seed, target_seed
        Their dataset seeds (all different: unseen scenes).
    sceneflow_scene, sceneflow_develop
        Render overrides of the SceneFlow analogue (its sampler: layout, depth range, texture
        everywhere; its render settings) and the sweep keys that develop it (projector off).
    target_scene
        Render overrides of the target's sampler (ambient level and spectra, albedo, dark and
        metal fractions, texture scale, depth range) and of its render settings.
    ablation_render
        Render overrides of the ablation's scenes (on top of ``target_scene``): the samples per
        pixel that keep the render noise below half the sensor noise at every strength (the
        scenes are rendered at the largest ambient ratio, 0.5: at projector 16 / ambient 144 spp
        the render / sensor noise there was 1.18 / 0.71 (image / phase); at 36 / 1024 spp it is
        0.38 / 0.38, and 0.37 / 0.29 with the edge-aware demosaic, over the first 2 scenes).
        The SceneFlow analogue's ambient 576 spp likewise (0.69 / 0.83 at 64 spp, 0.36 / 0.52 at
        256, 0.27 / 0.49 at 576); the source's 36 / 256 in ``study_quick.yaml`` (0.22 / 0.40).
    target_factors, target_extra
        The target's devices: factor -> strength (:data:`~synth.studies.domain_gap.factors.FACTORS`;
        a render factor selects the target's render) plus extra sweep keys.
    factors
        Ablation: factor -> strengths, the first being the zero (the factor absent).
    ablation_ambient_ratio
        The ambient ratio at which the ablation's other factors are applied; the ablation's
        scenes are rendered at the ambient factor's largest strength and scaled down to it.
    positive_control
        (factor, strength) of known large effect whose harm the tests must resolve. Quick:
        rectification 8 px, two rows of the small network's 1/4-resolution features and 2.6
        speckle cells (at 3 px, one cell, SGBM's EPE rises by 9 px but the networks', which
        compare features 4 px apart, by 0.0-0.1 px: 10 ablation scenes, seed 0).
    seeds, train_fraction
        Replicates of every run: replicate k trains with seed ``seeds[k]`` on its own random
        ``train_fraction`` of the training split (drawn from the seed).
    steps, train
        Fixed training length (the one-cycle schedule anneals over exactly it, the final model
        is kept) and :class:`~synth.train.loop.TrainConfig` fields shared by every run. Quick:
        the small network with the 1-px cost volume and its direct path to the scores
        (``level_px=1``, ``volume_skip=10``) on full-width 64x160 crops; without the two it did
        not match at all (its output did not move when the right image was shifted: d pred /
        d shift -0.004) and its in-domain "bias" of -0.3 to -0.55 px on the far wall was the
        training walls' disparity prior (600 steps, 21 source / 8 test images, seed 0, PPN:
        EPE 2.28 -> 1.41 px, bad-1 40.1 -> 14.9 % against SGBM's 2.60 / 20.9; wall median error
        -0.44 -> -0.07 px; RGB: 2.45 / 38.3 -> 1.42 / 16.8 against 2.54 / 18.1).
    masks, workers, torch_threads, deterministic
        Masks of training and scoring; processes; torch threads per process (fixed, so that a
        run's arithmetic is the same on any machine load); ``torch.use_deterministic_algorithms``.
    tests
        :class:`~synth.studies.domain_gap.statistics.StatsSettings` (α, power, bootstrap draws).
    noise_scenes
        Scenes of the render-noise budget (each rendered twice more).
    """

    generate_config: str = "study_quick.yaml"
    generate_overrides: tuple[str, ...] = ()
    num_source: int = 60
    num_sceneflow: int = 48
    num_target: int = 20
    source_seed: int = 100
    sceneflow_seed: int = 300
    target_seed: int = 200
    sceneflow_scene: dict[str, Any] = field(default_factory=lambda: {
        "scene.layout": "table", "scene.z_range_m": [0.6, 1.3], "scene.wall_z_m": [1.35, 1.6],
        "scene.min_objects": 5, "scene.max_objects": 10, "scene.p_texture": 1.0,
        "scene.texture_period_m": [0.01, 0.06], "scene.p_conductor": 0.05,
        "render.projector_spp": 4, "render.ambient_spp": 576})
    sceneflow_develop: dict[str, Any] = field(default_factory=lambda: {"projector.gain": 0.0})
    target_scene: dict[str, Any] = field(default_factory=lambda: {
        "scene.ambient_ratio_range": [0.2, 1.0], "scene.ambient_illuminants": ["A", "FL2", "FL11", "LED-RGB1"],
        "scene.p_dark": 0.3, "scene.p_bright": 0.2, "scene.p_conductor": 0.3, "scene.p_texture": 0.5,
        "scene.texture_period_m": [0.005, 0.03], "scene.z_range_m": [0.45, 1.1], "scene.wall_z_m": [1.15, 1.4],
        "render.ambient_spp": 144})
    ablation_render: dict[str, Any] = field(default_factory=lambda: {"render.projector_spp": 36, "render.ambient_spp": 1024})
    target_factors: dict[str, float] = field(default_factory=lambda: {
        "projector_gamma": 2.2, "defocus": 1.0, "chromatic_aberration": 0.6, "dlp_imbalance": 2.0,
        "rectification": 0.6, "isp_rendering": 2.0, "crosstalk": 0.2, "white_balance": 1.0, "noise": 2.0})
    target_extra: dict[str, Any] = field(default_factory=dict)
    factors: dict[str, tuple[float, ...]] = field(default_factory=_quick_factors)
    ablation_ambient_ratio: float = 0.1
    positive_control: tuple[str, float] = ("rectification", 8.0)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    train_fraction: float = 0.8
    steps: int = 600
    train: dict[str, Any] = field(default_factory=lambda: {
        "crop_hw": (64, 160), "batch": 4, "lr": 1e-3, "loss": "l1",
        "model_kwargs": {"full_res_regression": True, "refine": True, "level_px": 1, "volume_skip": 10.0}})
    runs: tuple[str, ...] = tuple(TRAIN_RUNS)
    masks: str = "nocc+lit"
    workers: int = 2
    torch_threads: int = 1
    deterministic: bool = True
    tests: StatsSettings = field(default_factory=StatsSettings)
    noise_scenes: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.tests, dict):
            object.__setattr__(self, "tests", StatsSettings(**self.tests))
        object.__setattr__(self, "factors", {k: tuple(float(x) for x in v) for k, v in self.factors.items()})
        object.__setattr__(self, "positive_control", (str(self.positive_control[0]), float(self.positive_control[1])))
        for r in self.runs:
            if r not in TRAIN_RUNS:
                raise ConfigError(f"study.runs: unknown run {r!r} (choose from {', '.join(TRAIN_RUNS)})")
        missing = [r for r in (*TABLE_RUNS, *(run for run, _ in ABLATION_NETS.values())) if r not in self.runs]
        if missing:
            raise ConfigError(f"study.runs: the table and the ablation need {sorted(set(missing))}")
        if min(self.num_source, self.num_sceneflow) < 5 or self.num_target < 2:
            raise ConfigError(f"study: num_source and num_sceneflow must be >= 5 (train, val and test), num_target "
                              f">= 2; got {self.num_source}, {self.num_sceneflow}, {self.num_target}")
        if len({self.source_seed, self.sceneflow_seed, self.target_seed}) != 3:
            raise ConfigError("study: source_seed, sceneflow_seed and target_seed must differ (unseen scenes)")
        if len(self.seeds) < 2 or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"study.seeds: need at least 2 distinct replicate seeds, got {list(self.seeds)}")
        if not 0.0 < self.train_fraction <= 1.0:
            raise ConfigError(f"study.train_fraction: must lie in (0, 1], got {self.train_fraction}")
        for name in ("workers", "torch_threads", "steps", "noise_scenes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"study.{name}: must be >= 1, got {getattr(self, name)}")
        for name in {**self.factors, **self.target_factors}:
            FACTORS.get_method(name, key="study.factors")
        for name, strengths in self.factors.items():
            if len(strengths) < 2:
                raise ConfigError(f"study.factors.{name}: need the zero and at least one strength, got {list(strengths)}")
        pc, ps = self.positive_control
        if ps not in self.factors.get(pc, ()) or ps == self.factors[pc][0]:
            raise ConfigError(f"study.positive_control: ({pc}, {ps:g}) must be a non-zero strength of an ablation factor")
        amb = self.factors.get("ambient")
        if amb is not None and not amb[0] <= self.ablation_ambient_ratio <= max(amb):
            raise ConfigError(f"study.ablation_ambient_ratio: {self.ablation_ambient_ratio} outside the ambient "
                              f"factor's strengths {list(amb)}")
        forbidden = {"steps", "val_every", "seed", "dataset", "input", "masks"} & set(self.train)
        if forbidden:
            raise ConfigError(f"study.train: {sorted(forbidden)} are set by the study (steps, seeds, runs)")

    @property
    def ablation_ratio_rendered(self) -> float:
        """The ambient ratio the ablation's scenes are rendered at (the ambient factor's largest
        strength, or the nominal ratio without an ambient factor)."""
        amb = self.factors.get("ambient")
        return max(amb) if amb else self.ablation_ambient_ratio


#: Presets of ``synth study --mode``. quick: this 2-core CPU machine, meant for <= 30 min, but
#: with the samples per pixel of the noise budget it costs about 7,200 CPU s (estimated from the
#: measured cost of one sample: source 11 CPU s, ablation 27; one training step 0.32 CPU s with
#: the 1-px cost volume, ``level_px=1``, on 64x160 crops, 0.17 with the 4-px one on 64x128):
#: about 60 min on 2 quiet cores (about 40 min at 3 seeds x 300 steps); gpu: one GPU, <= 15 min by
#: design (not measured: no GPU was lent); full: a GPU node, the paper's scale.
STUDY_MODES: dict[str, StudyConfig] = {
    "quick": StudyConfig(),
    "gpu": StudyConfig(
        # 320x200 px: a render pixel is a 6x6 block of native pixels, read by one native pixel
        generate_config="study_quick.yaml", generate_overrides=(
            "rig.resolution_scale=0.16666666666666666", "pattern.cell_px=14",
            "camera.sensor.projector_gain=0.027777777777777776", "camera.sensor.ambient_level=0.027777777777777776"),
        num_source=200, num_sceneflow=200, num_target=60, seeds=tuple(range(8)), steps=6000,
        target_factors={"projector_gamma": 2.2, "defocus": 2.0, "chromatic_aberration": 1.2, "dlp_imbalance": 2.0,
                        "rectification": 1.2, "isp_rendering": 2.0, "crosstalk": 0.2, "white_balance": 1.0, "noise": 2.0},
        factors={**_quick_factors(), "defocus": (0.0, 1.0, 2.0, 3.6), "chromatic_aberration": (0.0, 0.6, 1.2, 2.4),
                 "rectification": (0.0, 0.6, 1.2, 6.0)},
        positive_control=("rectification", 6.0),
        train={"crop_hw": (128, 256), "batch": 8, "lr": 1e-3, "loss": "l1",
               "model_kwargs": {"full_res_regression": True, "refine": "warp"}}, workers=4),
    "full": StudyConfig(
        generate_config="study_full.yaml", num_source=2000, num_sceneflow=2000, num_target=200, seeds=tuple(range(8)),
        # strengths in px scale with the 6x larger image (960x600 instead of 160x100)
        target_factors={"projector_gamma": 2.2, "defocus": 6.0, "chromatic_aberration": 3.6, "dlp_imbalance": 2.0,
                        "rectification": 3.6, "isp_rendering": 2.0, "crosstalk": 0.2, "white_balance": 1.0, "noise": 2.0},
        factors={**_quick_factors(), "defocus": (0.0, 3.0, 6.0, 11.0), "chromatic_aberration": (0.0, 1.8, 3.6, 7.2),
                 "rectification": (0.0, 1.8, 3.6, 18.0), "noise": (1.0, 2.0, 4.0)},
        positive_control=("rectification", 18.0), steps=60000,
        train={"crop_hw": (256, 512), "batch": 8, "lr": 2e-4, "loss": "l1",
               "model_kwargs": {"channels": 64, "agg_channels": 64, "full_res_regression": True, "refine": "warp",
                                "refine_channels": 32}}),
}


def study_config(mode: str, **overrides: Any) -> StudyConfig:
    """A preset of :data:`STUDY_MODES` with field overrides (``train``, ``factors`` and ``tests``
    fields are merged into the preset's, not replaced)."""
    if mode not in STUDY_MODES:
        raise ConfigError(f"--mode: {mode!r} is not one of {', '.join(STUDY_MODES)}")
    base = STUDY_MODES[mode]
    for name in ("train", "factors"):
        if name in overrides:
            overrides[name] = {**getattr(base, name), **overrides[name]}
    if "tests" in overrides and isinstance(overrides["tests"], dict):
        overrides["tests"] = replace(base.tests, **overrides["tests"])
    return replace(base, **overrides)
