"""The domain-gap study (``synth study``): the paper's Table 1 and a factor-by-factor ablation,
with seeds, confidence intervals and a plateau criterion, on synthetic data.

Renders (``synth generate``; the only Mitsuba work, recorded in ``result["renders"]``)::

    source            speckle scenes (source seed), the nominal camera and projector
    target_nominal    unseen scenes (target seed), the nominal camera and projector
    target_render_*   the same unseen scenes re-rendered with a projector setting that needs a
                      render (the uncompensated projector gamma: the target's and the ablation's)

Everything else is a ``synth sweep`` of those linear passes (Mitsuba never runs):

``textured``  the SceneFlow analogue: the source re-developed with the projector off and the
              ambient raised (:attr:`StudyConfig.textured`)
``speckle``   the source as rendered
``target``    the real-like target: the uncompensated-gamma render of the unseen scenes,
              re-developed with defocus, chromatic aberration, a DLP exposure imbalance, a
              rectification residual and another ISP (:attr:`StudyConfig.target_factors`,
              :attr:`StudyConfig.target_extra`)
ablation      one physical factor at a time (:data:`FACTORS`) at several strengths, on the
              nominal render of the unseen scenes (``projector_gamma`` uses the re-renders)

Networks: :data:`TRAIN_RUNS` x :attr:`StudyConfig.seeds` (the seed sets the weights, the batch
order and the augmentation). Each run trains until its in-domain validation EPE plateaus
(:class:`PlateauConfig`, :func:`plateau_reached`) or its step cap is reached; the report
records which.

Statistics: every network figure is the mean over seeds with a two-sided 95 % Student-t
interval, ``mean ± t_{0.975, n-1} s / sqrt(n)`` (:func:`mean_ci`). SGBM has no seed: its figures
are exact (zero width). An ordering of the paper *holds* or *fails* only when the intervals
separate (:func:`evaluate_claim`), otherwise it is *not resolved*. An ablation effect is the
per-seed paired difference EPE(strength) - EPE(zero) of the same network, with its interval.

Output folder::

    renders/<name>/                 generated datasets
    domains/{textured,target}/      sweeps
    ablation/<factor>/s<k>/         sweeps (one per non-nominal strength)
    runs/<run>/seed<k>/             training runs (synth train layout + study_run.json)
    study.json  study.md  table.txt  *.png

Modules: :mod:`~synth.studies.domain_gap.statistics` (intervals, orderings, verdicts),
:mod:`~synth.studies.domain_gap.factors` (the ablation's physical factors),
:mod:`~synth.studies.domain_gap.plan` (:class:`StudyConfig`, the modes),
:mod:`~synth.studies.domain_gap.data` (renders and sweeps), :mod:`~synth.studies.domain_gap.jobs`
(training and scoring units, the one process pool), :mod:`~synth.studies.domain_gap.run`
(:func:`run_study`), :mod:`~synth.studies.domain_gap.report` and
:mod:`~synth.studies.domain_gap.plots`.
"""

from __future__ import annotations

from synth.studies.domain_gap.factors import FACTORS, Factor, NominalCamera
from synth.studies.domain_gap.plan import (
    ABLATION_NETS,
    INPUTS,
    STUDY_MODES,
    TABLE_RUNS,
    TRAIN_RUNS,
    PlateauConfig,
    StudyConfig,
    plateau_reached,
    study_config,
)
from synth.studies.domain_gap.report import format_table, write_report
from synth.studies.domain_gap.run import rewrite_report, run_study
from synth.studies.domain_gap.statistics import CLAIMS, Claim, MeanCI, compare, evaluate_claim, factor_verdict, mean_ci

__all__ = [
    "ABLATION_NETS", "CLAIMS", "FACTORS", "INPUTS", "STUDY_MODES", "TABLE_RUNS", "TRAIN_RUNS", "Claim", "Factor", "MeanCI",
    "NominalCamera", "PlateauConfig", "StudyConfig", "compare", "evaluate_claim", "factor_verdict", "format_table",
    "mean_ci", "plateau_reached", "rewrite_report", "run_study", "study_config", "write_report",
]
