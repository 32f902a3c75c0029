"""Issue 21.5, the README figures: the Monte Carlo cost of sampling the projector aperture.

The default pattern on a plane at 0.6 m (default thin lens, f/1.8 focused at 0.75 m: CoC 3.5
projector px), ``defocus: aperture`` at 4, 16 and 64 spp (two seeds each: the noise) against
``prefiltered``. Run: ``PYTHONPATH=. python docs/measurements/projector_aperture_noise.py``.
"""

import time

import cv2
import numpy as np

from synth.config import load_config
from synth.pipeline import GenerationContext
from synth.render.passes import render_sample
from synth.scene.analytic import plane_scene

out = {}
for mode in ("prefiltered", "aperture"):
    for spp in ([4] if mode == "prefiltered" else [4, 16, 64]):
        cfg = load_config(None, ["rig.resolution_scale=0.2", "camera.optics.model=pinhole",
                                 f"rig.projector.optics.defocus={mode}", f"render.projector_spp={spp}",
                                 "render.projector_max_depth=2"])
        ctx = GenerationContext.build(cfg)
        t = time.perf_counter()
        r = render_sample(plane_scene(0.6, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, ctx.projector_image, ctx.spectra,
                          cfg.render, 1, passes=("projector",))
        out[mode, spp] = (r.projector[0].astype(np.float64), time.perf_counter() - t, r.gt[0].lit)
        if mode == "aperture":
            r2 = render_sample(plane_scene(0.6, ambient_radiance_w_m2_sr_nm=0.0), ctx.rig, ctx.projector_image,
                               ctx.spectra, cfg.render, 2, passes=("projector",))
            out[mode, spp, 2] = r2.projector[0].astype(np.float64)
ref, t_ref, lit = out["prefiltered", 4]
lit = cv2.erode(lit.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
print(f"prefiltered 4 spp: {t_ref:.1f} s")
for spp in (4, 16, 64):
    img, t, _ = out["aperture", spp]
    d = (img - ref)[lit]
    n = (img - out["aperture", spp, 2])[lit] / np.sqrt(2)
    print(f"aperture {spp} spp: {t:.1f} s; noise (two seeds) RMS/mean {np.sqrt(np.mean(n**2)) / ref[lit].mean():.4f}; "
          f"RMS (aperture - prefiltered) / mean = {np.sqrt(np.mean(d**2)) / ref[lit].mean():.4f}; mean bias {d.mean() / ref[lit].mean():+.5f}")
