# The domain-gap study's quick preset (`synth study --mode quick`): a 2-core CPU run in <= 30 min.
# Also a plain `synth generate --config` file. It defines the study's *source* sampler and its
# *nominal* camera and projector; the study's other domains and its factors
# (synth.studies.domain_gap.FACTORS) are set on top of it (synth.studies.domain_gap.plan).
#
# The problem is shrunk, and scaled so that the physics stays that of the paper's rig:
# * 1/12 resolution: 160x100 px, fx 170.6 px, disparity 19-56 px over z 0.5-1.5 m (ndisp 64);
# * the speckle cell is 28 projector px (default 4), so that a cell spans ~3.1 camera px
#   (camera fx / projector fx = 170.6 / 1536 px per projector px); at 16 px cells (1.8 camera
#   px) the Bayer mosaic alone left a median phase error of about 24 degrees;
# * the sensor has the noise of one native IMX249 pixel (full well 32,400 e-, K 0.126 DN/e-,
#   sigma_d 7.2 e-: the built-in defaults) and collects the light of one (1/144 of the 12x12-binned
#   render pixel's: sensor.projector_gain = ambient_level = 1/144), so auto exposure lands where a
#   binned pixel's would (light and well scale together: above one 4.2 ms DLP colour cycle; with
#   the native well and the binned light it lands at ~0.1 ms and the colour sequence shows one
#   primary only) and every pixel is as noisy as the paper's camera's. With the 12x12-binned noise
#   instead (12x less) the renders' Monte Carlo noise was 7x the sensor noise (measured, below);
# * spp where the noise budget needs them (synth.studies.domain_gap.noise_budget: render noise
#   through the camera vs sensor noise, which must stay below 0.5): at projector 16 / ambient 64
#   spp the source measured 0.37 / 0.55 (image / phase), above the bar; hence projector 36 (6x6
#   grid), ambient 256 (16x16): 0.22 / 0.40; direct light only, the ambient pass as one
#   three-band render;
# * texture on a minority of the surfaces (p_texture 0.2): the speckle is the cue to learn;
# * both network inputs come from the same developed 8-bit image: PPN decodes im*.png (its tone
#   curve inverted), and its encoding carries no albedo (cos, sin, fringe visibility).
# Nominal = what the source domain sees: the projector gamma precompensated, no camera defocus,
# no lateral colour, exact rectification, exposure synchronised to the DLP colour cycles.
schema_version: 1
seed: 100
rig:
  resolution_scale: 0.08333333333333333
pattern:
  cell_px: 28
  precompensate: true
render:
  projector_spp: 36
  ambient_spp: 256
  projector_max_depth: 2
  ambient_max_depth: 2
  ambient_spectral: joint
scene:
  # a dim lab to a bright office
  ambient_ratio_range: [0.02, 0.5]
  ambient_illuminants: [D65, D50, LED-B3]
  p_texture: 0.2
  texture_period_m: [0.03, 0.15]
camera:
  sensor:
    # the big-pixel sensor: one native IMX249 pixel per render pixel, as above. The native-pitch mosaic (the default since
    # issue 20) would divide the light again among the native pixels of each render pixel
    # (measured on the quick source with it: median lit pixel 0.4 % of full scale at the
    # 50 ms cap and 4x gain) and develop every 160x100 image at 1920x1200
    mosaic_pitch: binned
    projector_gain: 0.006944444444444444
    ambient_level: 0.006944444444444444
    shot_noise: gaussian
  optics:
    model: thinlens
    lateral_ca_ppm: [0.0, 0.0, 0.0]
    defocus: none
ppn:
  source: image_u8
  encoding: cos_sin_visibility
