"""Issue 21.1, the bug's size: the round-two ambient label (each primary weighted by its mean
drive) against the ratio measured on a rendered white plane under the real pattern, γ 2.2,
uncompensated and precompensated (continuous drive, as round two). The fixed label is tested in
``tests/test_projector.py -k ambient_ratio_label``. Run:
``PYTHONPATH=. python docs/measurements/ambient_label_round_two.py``.
"""

import dataclasses

import cv2
import numpy as np

from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.render.passes import render_sample
from synth.scene.analytic import plane_scene
from synth.scene.config import SceneSamplerConfig
from synth.scene.layouts import sample_ambient

for sets in (["rig.projector.response={model: gamma, gamma: 2.2}", "rig.projector.bit_depth=null"],
             ["rig.projector.response={model: gamma, gamma: 2.2}", "pattern.precompensate=true", "rig.projector.bit_depth=null"]):
    cfg = load_config(None, ["rig.resolution_scale=0.05", "camera.optics.model=pinhole", "rig.projector.optics.model=pinhole",
                             "render.projector_spp=4", "render.ambient_spp=16", "render.projector_max_depth=2", *sets])
    ctx = GenerationContext.build(cfg)
    old = dataclasses.replace(ctx.scene_rig, projector_mean_emission=tuple(ctx.pattern.rgb.astype(np.float64).reshape(-1, 3).mean(0)))
    scfg = SceneSamplerConfig(ambient_setups={"constant": 1.0}, ambient_ratio_range=(0.2, 0.2), ambient_illuminants=["D65"])
    amb = sample_ambient(scfg, old, np.random.default_rng(0))
    r = render_sample(plane_scene(1.0).model_copy(update={"ambient": amb}), ctx.rig, ctx.projector_image, ctx.spectra, cfg.render, 1)
    lit = cv2.erode(r.gt[0].lit.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    m = r.ambient[0][lit].astype(np.float64).sum() / r.projector[0][lit].astype(np.float64).sum()
    print(sets, "round-two label 0.2, measured", round(m, 4), "ratio", round(m / 0.2, 4))
