# The paper's rig at full resolution: two 1920x1200 Basler acA1920-40gc (IMX249, 5.86 um, 12 mm,
# f/4 thin lens focused at 0.75 m), 165 mm baseline, a 1280x720 DLP LED projector between them
# (gamma response, precompensated pattern, thin-lens optics, colour sequence), objects at
# 0.5-1.5 m (disparity about 225-680 px). Everything not set here is render_configs/default.yaml
# (the built-in defaults).
# At full resolution a camera pixel covers 0.75 projector pixels (a speckle cell, 4 projector px,
# spans about five camera pixels at 1 m), so fewer of them straddle cell edges than at 1/3 scale
# and the projector pass needs fewer samples: a 4 x 4 grid with the box pre-filter.
# Noise budget and seconds per pair: the `noise` and `fullres` sections of `make bench`.
schema_version: 1
seed: 0
rig:
  resolution_scale: 1.0
render:
  projector_spp: 16
  ambient_spp: 4
pattern:
  # the projector's gamma inverted in the pattern file, as a careful user does (the demo preset,
  # render_configs/default.yaml, shows the uncorrected device instead)
  precompensate: true
camera:
  sensor:
    # metered per frame from the linear passes (the median lit pixel at 45 % of full scale, at
    # most 1 % of the lit pixels saturated), like a camera's auto exposure; 50 ms at most
    auto_exposure: true
    exposure_s: 0.05
