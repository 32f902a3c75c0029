# The domain-gap study's quick preset (`synth study --mode quick`): a 2-core CPU run in <= 30 min.
# Also a plain `synth generate --config` file. It defines the study's *nominal* camera and
# projector; the study's factors (synth.studies.domain_gap.FACTORS) are applied to it one at a time.
#
# The problem is shrunk, and scaled so that the physics stays that of the paper's rig:
# * 1/12 resolution: 160x100 px, fx 170.6 px, disparity 19-56 px over z 0.5-1.5 m (ndisp 64);
# * the speckle cell is 16 projector px (default 4), so that a cell still spans ~1.8 camera px
#   (the 640x400 demo preset: ~1.8 px with 4 px cells); with 4 px cells at this resolution the
#   speckle is sub-pixel and averages out (measured: SGBM EPE 7.2 px on RGB instead of 5.4);
# * the sensor is a 12x12 bin of the native IMX249 pixel (a render pixel IS such a bin, see
#   rig.resolution_scale): full well, dark current and 1/gain x144, read noise and DSNU x12.
#   With the native well instead, auto exposure lands at ~0.1 ms, below one 4.2 ms DLP colour
#   cycle, and the colour sequence then shows one primary only (measured gains [3.1, 0, 0]);
# * low spp, direct light only, the ambient pass as one three-band render.
# Nominal = what the source domain sees: the projector gamma precompensated, no camera defocus,
# no lateral colour, exact rectification, exposure synchronised to the DLP colour cycles.
schema_version: 1
seed: 100
rig:
  resolution_scale: 0.08333333333333333
pattern:
  cell_px: 16
  precompensate: true
render:
  projector_spp: 4
  ambient_spp: 4
  projector_max_depth: 2
  ambient_max_depth: 2
  ambient_spectral: joint
scene:
  # dim lab to daylight from a window (the study's ambient factor is swept on top)
  ambient_ratio_range: [0.02, 3.0]
  p_texture: 0.8
  texture_period_m: [0.03, 0.15]
camera:
  sensor:
    saturation_e: 4665600.0
    gain_dn_per_e: 0.000874271262002743
    dark_noise_e: 86.4
    dsnu_e: 12.0
    dark_current_e_per_s: 720.0
    shot_noise: gaussian
  optics:
    model: thinlens
    lateral_ca_ppm: [0.0, 0.0, 0.0]
    defocus: none
