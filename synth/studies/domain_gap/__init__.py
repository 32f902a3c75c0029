"""The domain-gap study (``synth study``): the paper's Table 1 on a cross-scene target and a
factor-by-factor ablation in physical units, with replicated training, per-image scores and tests
that can resolve an effect (and a positive control showing that they do).

Renders (:func:`synth.dataset.generate.generate_dataset`, the only Mitsuba work)::

    renders/source          speckle scenes of the source sampler, the nominal camera and projector
    renders/sceneflow       the SceneFlow analogue's own scenes (another layout and depth range,
                            texture everywhere; the projector is switched off by its sweep)
    renders/target_scenes   the cross-scene target's sampler (brighter, coloured ambient light,
                            other albedos, more dark and metal surfaces, finer texture, nearer)
                            with the nominal devices: "target scenes, source camera"
    renders/target_render   the same scenes with the target's render-time device (projector gamma)
    renders/ablation*       the same scenes at one fixed ambient ratio (and the render-time factors)

Sweeps (:func:`synth.dataset.sweep.sweep_dataset`): ``domains/textured`` (projector off),
``domains/target`` (the target's camera: defocus, lateral colour, DLP imbalance, rectification
residual, another ISP, crosstalk that differs left and right, white balance for the wrong
illuminant, native-pixel noise) and ``ablation/<point>`` (one factor at one strength).

Training: every run of :data:`TRAIN_RUNS` is replicated (seed and training subset), fixed length,
final model kept. Scoring: per-image EPE, D1, bad-1, bad-2 of every model and SGBM on every
evaluation image. Statistics (:mod:`~synth.studies.domain_gap.statistics`): crossed bootstrap over
replicates and scenes, one-sided Holm-corrected tests of the paper's orderings
(:mod:`~synth.studies.domain_gap.orderings`), variance components, minimum detectable effects.

Output folder::

    renders/  domains/  ablation/  replicates/<domain>/r<k>/  runs/<run>/r<k>/
    study.json  study.md  table.txt  *.png

Modules: :mod:`~synth.studies.domain_gap.plan` (:class:`StudyConfig`, the modes),
:mod:`~synth.studies.domain_gap.factors` (the physical factors), :mod:`~synth.studies.domain_gap.data`
(renders, sweeps, replicate subsets), :mod:`~synth.studies.domain_gap.noise_budget`,
:mod:`~synth.studies.domain_gap.jobs` (training and scoring units; ``_map``, the one process pool),
:mod:`~synth.studies.domain_gap.run` (:func:`run_study`), :mod:`~synth.studies.domain_gap.analysis`,
:mod:`~synth.studies.domain_gap.report`, :mod:`~synth.studies.domain_gap.report_text` and
:mod:`~synth.studies.domain_gap.plots`.
"""

from __future__ import annotations

from synth.studies.domain_gap.factors import FACTORS, Factor, NominalCamera
from synth.studies.domain_gap.orderings import CLAIMS, Claim, evaluate_claims
from synth.studies.domain_gap.plan import (
    ABLATION_NETS,
    INPUTS,
    STUDY_MODES,
    TABLE_RUNS,
    TRAIN_RUNS,
    StudyConfig,
    study_config,
)
from synth.studies.domain_gap.report import format_table, write_report
from synth.studies.domain_gap.run import rewrite_report, run_study, strip_timing
from synth.studies.domain_gap.statistics import StatsSettings

__all__ = [
    "ABLATION_NETS", "CLAIMS", "FACTORS", "INPUTS", "STUDY_MODES", "TABLE_RUNS", "TRAIN_RUNS", "Claim", "Factor",
    "NominalCamera", "StudyConfig", "StatsSettings", "evaluate_claims", "format_table", "rewrite_report", "run_study",
    "strip_timing", "study_config", "write_report",
]
