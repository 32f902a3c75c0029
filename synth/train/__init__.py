"""``synth.train``: the trainer plugin (``pip install .[train]`` for the torch parts).

Modules (importing this package never imports torch; the modules marked torch do):

=============================  ==============================================================
:mod:`synth.train.samples`     split lists, sample folders, input images, GT and ``valid`` masks
:mod:`synth.train.augment`     phase-safe augmentations (crop, scale, stereo flip, equal gain)
:mod:`synth.train.onthefly`    sensor/ISP/PPN re-development of stored linear passes per item
:mod:`synth.train.dataset`     :class:`~synth.train.dataset.SynthStereoDataset` (torch), the
                               RAFT-Stereo / IGEV ``StereoDataset.__getitem__`` contract
:mod:`synth.train.metrics`     EPE, D1 (> 3 px), bad-1/2, KITTI D1, as IGEV's ``validate_sceneflow``
:mod:`synth.train.baselines`   OpenCV StereoSGBM on RGB or PPN input
:mod:`synth.train.export`      FlyingThings3D-shaped export that their ``SceneFlowDatasets`` reads
:mod:`synth.train.pointcloud`  disparity -> coloured PLY point cloud, depth (error) maps
:mod:`synth.train.models`      stereo network registry and the small CPU baseline (torch)
:mod:`synth.train.loop`        ``synth train``: AdamW + one-cycle, checkpoints, resume (torch)
=============================  ==============================================================

The domain-gap study (``synth study``) built on these is :mod:`synth.studies.domain_gap`.

Why the augmentations are restricted: the pattern codes the projector column in the *ratios* of
R, G, B (the wrapped phase φ of eqs. 1-3). Hue jitter, desaturation, channel swaps or any other
per-channel colour change alter φ itself and so destroy the code; only a gain and an offset equal
on all channels (I -> ρ·I + a) leave φ unchanged, which is why that is the only photometric
augmentation offered, and only for radiometric (``rgb``) input. See :mod:`synth.train.augment`.
"""

from __future__ import annotations

__all__ = ["augment", "baselines", "dataset", "export", "loop", "metrics", "models", "onthefly", "pointcloud", "samples"]
