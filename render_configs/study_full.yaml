# The domain-gap study's full preset (`synth study --mode full`), for a GPU node / cluster:
# the paper's rig at 1/2 resolution (960x600 px, fx 1024 px, disparity 113-338 px, ndisp 352),
# production spp. The speckle keeps its 4 px cells (~2.7 camera px per cell at this resolution).
# The sensor is a 2x2 bin of the native pixel (full well, dark current, 1/gain x4; read noise and
# DSNU x2), so that auto exposure stays above one DLP colour cycle as at full resolution.
# Nominal camera and projector as in study_quick.yaml.
schema_version: 1
seed: 100
rig:
  resolution_scale: 0.5
pattern:
  precompensate: true
render:
  projector_spp: 64
  ambient_spp: 64
  projector_max_depth: 3
  ambient_max_depth: 3
scene:
  # dim lab to daylight from a window (the study's ambient factor is swept on top)
  ambient_ratio_range: [0.02, 3.0]
  p_texture: 0.8
  texture_period_m: [0.01, 0.1]
camera:
  sensor:
    saturation_e: 129600.0
    gain_dn_per_e: 0.03147376543209877
    dark_noise_e: 14.4
    dsnu_e: 2.0
    dark_current_e_per_s: 20.0
    shot_noise: gaussian
  optics:
    model: thinlens
    lateral_ca_ppm: [0.0, 0.0, 0.0]
    defocus: none
