# The domain-gap study's full preset (`synth study --mode full`), for a GPU node / cluster:
# the paper's rig at 1/2 resolution (960x600 px, fx 1024 px, disparity 113-338 px, ndisp 352),
# production spp. The speckle has 5 px cells (~3.3 camera px per cell at this resolution; the
# default 4 px gives 2.7).
# The sensor is a 2x2 bin of the native pixel (full well, dark current, 1/gain x4; read noise and
# DSNU x2), so that auto exposure stays above one DLP colour cycle as at full resolution.
# Source sampler, nominal camera and projector, PPN input and encoding as in study_quick.yaml.
schema_version: 1
seed: 100
rig:
  resolution_scale: 0.5
pattern:
  cell_px: 5
  precompensate: true
render:
  projector_spp: 64
  ambient_spp: 64
  projector_max_depth: 3
  ambient_max_depth: 3
scene:
  # a dim lab to a bright office
  ambient_ratio_range: [0.02, 0.5]
  ambient_illuminants: [D65, D50, LED-B3]
  p_texture: 0.2
  texture_period_m: [0.01, 0.1]
camera:
  sensor:
    # the big-pixel sensor: the 2x2-binned pixel its sensor values describe. The native-pitch mosaic (the default since
    # issue 20) would divide the light again among the native pixels of each render pixel
    # (measured on the quick source with it: median lit pixel 0.4 % of full scale at the
    # 50 ms cap and 4x gain) and develop every 160x100 image at 1920x1200
    mosaic_pitch: binned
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
ppn:
  source: image_u8
  encoding: cos_sin_visibility
