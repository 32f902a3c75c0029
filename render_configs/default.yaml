# The built-in defaults of synth, spelled out: `synth generate` without --config uses exactly these
# values (tests/test_defaults.py checks that this file and the code agree). The demo preset: the
# paper's rig (two Basler acA1920-40gc, 12 mm lenses, 165 mm baseline, an XGIMI Z6X-like DLP LED
# projector) at 1/3 resolution (640x400), with the realistic camera optics and projector device on.
# Regenerate it with `python -m synth.config --write-default render_configs/default.yaml`.
# config schema version
schema_version: 1
# dataset seed
seed: 0
rig:
  camera:
    # native sensor width
    width_px: 1920
    # native sensor height
    height_px: 1200
    # native pixel pitch
    pixel_pitch_um: 5.86
    # lens focal length
    focal_length_mm: 12.0
  # distance between camera centres
  baseline_m: 0.165
  projector:
    # x position in the rig frame; None = midway between the cameras
    x_offset_m: null
    # y position in the rig frame (down is +)
    y_offset_m: 0.0
    # throw distance / image width
    throw_ratio: 1.2
    # horizontal FOV; overrides throw_ratio
    fov_x_deg: null
    # radiant power of the R, G, B primaries at full drive (W), spread over the image
    power_w: [0.35, 0.45, 0.3]
    # spectra/ table with columns spd_r, spd_g, spd_b
    spds: projector_led_approx
    # bits per primary of the displayed drive: the pattern (after pattern.precompensate) is shown
    # at the levels round(p (2^b - 1)) / (2^b - 1), as a projector shows its 8-bit input (HDMI: 8
    # bits per channel); null: a continuous drive (round two)
    bit_depth: 8
    # drive -> light of each primary: model linear|gamma|lut, contrast_ratio (black level),
    # per-primary gain (synth.rig.projector)
    response:
      # a key of PROJECTOR_RESPONSES: linear, gamma, lut
      model: gamma
      # exponent of model 'gamma' (or one per primary)
      gamma: 2.2
      # model 'lut': a spectra/ table (columns drive,r,g,b), or the rows [drive, r, g, b] inline
      # (0..1, rising from [0, 0, 0, 0] to [1, 1, 1, 1]; linear interpolation between rows; what
      # synth fit writes for a measured curve)
      lut: projector_response_dlp_approx
      # full white / full black per primary; black level = 1/contrast_ratio (inf-like large
      # values: no black level)
      contrast_ratio: 1000.0
      # per-primary gain of the light (applied after rendering: sweepable)
      gain: [1.0, 1.0, 1.0]
    # the DLP colour sequence: model continuous|dlp|dlp_bitplane, frame_rate_hz, cycles_per_frame,
    # segments, start_phase, bitplanes, bitplane_order (synth.rig.projector; after the render
    # except dlp_bitplane, which is rendered per sample)
    sequence:
      # a key of PROJECTOR_SEQUENCES: 'continuous' (all primaries always on, no time
      # multiplexing), 'dlp' (colour segments in turn: a gain per primary, after the render) or
      # 'dlp_bitplane' (each segment shows its primary's level as binary-weighted bit-planes: an
      # exposure that cuts a segment sees a level-dependent error; rendered per sample, needs a
      # fixed exposure)
      model: dlp
      # input frame rate
      frame_rate_hz: 60.0
      # colour cycles per frame (the colour rate is frame_rate_hz x cycles_per_frame)
      cycles_per_frame: 4
      # the colour cycle: (primary, fraction of the cycle) in order; the fractions sum to 1 and
      # every primary appears
      segments: [[R, 0.32], [G, 0.4], [B, 0.28]]
      # exposure start as a fraction of the frame; None: random per sample, from the sample seed
      start_phase: null
      # model 'dlp_bitplane': binary-weighted bit-planes per primary (the DMD's pulse-width
      # modulation depth of the emitted light)
      bitplanes: 8
      # model 'dlp_bitplane': order of the bit-planes within each colour segment (msb_first: the
      # longest plane, weight 2^(b-1)/(2^b-1) of the segment, first)
      bitplane_order: msb_first
    # the projector lens: model pinhole|thinlens, f_number, focal_length_mm, focus_distance_m,
    # lateral_ca_ppm, distortion (synth.rig.projector)
    optics:
      # a key of PROJECTOR_LENS_MODELS: pinhole (ideal) or thinlens
      model: thinlens
      # the lens f-number (thinlens)
      f_number: 1.8
      # the lens focal length (sets the aperture diameter f/N of the thin lens)
      focal_length_mm: 6.1
      # distance of the plane in focus (thinlens)
      focus_distance_m: 0.75
      # radial magnification of the R, G, B slide images, ppm
      lateral_ca_ppm: [400.0, 0.0, -500.0]
      # radial distortion (k1, k2) of the projected image on normalised coordinates (positive:
      # pincushion)
      distortion: [0.02, 0.0]
      # (vertical, horizontal) shift of the projected image's centre from the lens axis, as a
      # fraction of half the image's height / width (the projector industry's offset: 1.0 = '100
      # %', the image's bottom edge on the axis; positive: up, right). Real DLPs sit at 100-120 %
      # vertical (TI pico designs, the XGIMI class), which, untilted, lights only the upper half
      # of the rig's views: the rig's projector has no tilt, so the default 0 stands for a
      # projector aimed at the views (labelled choice, not a measurement); shifts are rounded to
      # whole projector pixels
      lens_offset: [0.0, 0.0]
      # relative illumination cos^n(θ) of the projected image (θ from the lens axis; 4: the
      # natural cos⁴ law). thinlens default 2: 0.81 at the corner of the default image, inside the
      # 75-90 % ANSI uniformity of small DLP datasheets (projection lenses beat cos⁴, 0.66 there,
      # by design); an approximation, not a measurement
      falloff_exponent: 2.0
      # how the thin lens's defocus is rendered: 'prefiltered' (the pattern blurred by the circle
      # of confusion at each point's distance, from a stack of disc-blurred patterns blended
      # between levels 0.25 projector px apart: no Monte Carlo noise) or 'aperture' (a random
      # point of the lens per sample: exact in the mean, noisy)
      defocus: prefiltered
  # render resolution / native resolution (intrinsics scale with it; a render pixel is a bin of
  # native pixels). The default 1/3 (640x400) is the demo preset's; render_configs/paper.yaml
  # renders at 1.0
  resolution_scale: 0.3333333333333333
  # spectra/ table with columns qe_r, qe_g, qe_b
  camera_qe: camera_qe_imx249_approx
pattern:
  # Projector width, pixels.
  width_px: 1280
  # Projector height, pixels.
  height_px: 720
  # Speckle cell size, projector pixels (each cell is a constant cell_px x cell_px block;
  # width/height need not be multiples, the upsampled grid is cropped).
  cell_px: 4
  # Fringe period of the phase map before scrambling, cells.
  period_cells: 16.0
  # Background intensity a^p, 0..1 projector drive.
  a: 0.5
  # Amplitude b^p, > 0, with 0 <= a - b and a + b <= 1.
  b: 0.5
  # Seed of the PCG64 generator that scrambles the phase.
  seed: 0
  # Scramble method, a name in SCRAMBLE_METHODS.
  scramble: permute_fringe
  # Permutation of the (R, G, B) output channels: out[..., i] = rgb[..., perm[i]].
  channel_permutation: [0, 1, 2]
  # Write the inverse of the projector's response curve (rig.projector.response) into the pattern,
  # as a careful user does, so that the emitted light follows the ideal three-step pattern (its
  # black level stays: a constant offset, which PPN cancels).
  precompensate: false
  # Axis along which the unscrambled fringe phase increases.
  fringe_axis: x
scene:
  # fewest objects per scene
  min_objects: 3
  # most objects per scene
  max_objects: 8
  # every vertex of every object lies at a depth z in this range
  z_range_m: [0.5, 1.5]
  # depth range of the back wall (must lie behind z_range_m)
  wall_z_m: [1.55, 1.8]
  # horizontal plane below the cameras' axis that objects may rest on
  support: floor
  # height range of the floor plane below the optical axis (y > 0 is down)
  floor_y_m: [0.28, 0.4]
  # height range of the table top below the optical axis
  table_y_m: [0.15, 0.25]
  # table width range (along x)
  table_width_m: [1.0, 1.6]
  # depth range of the table's front edge (it reaches back to the wall)
  table_near_z_m: [0.55, 0.8]
  # probability that an object rests on the support
  p_rest_on_support: 0.6
  # range of an object's characteristic size (about its largest extent)
  object_size_m: [0.06, 0.25]
  # shape kinds to draw objects from (uniformly)
  object_kinds: [box, icosphere, cylinder, capsule, torus, blob, superquadric]
  # P(rough plastic) per object
  p_roughplastic: 0.35
  # rough-plastic GGX roughness
  alpha_range: [0.05, 0.35]
  # P(ColorChecker reflectance), else a smooth random one
  p_colorchecker: 0.5
  colorchecker_chart: BabelColor Average
  # colour-science illuminants the ambient light is drawn from
  ambient_illuminants: [D65, D50, A, FL2, FL11, LED-B3]
  # ambient radiance at 560 nm (log-uniform); 1.3e-3 ~ 300 lux D65 on a horizontal surface. The
  # default keeps the ambient at roughly 3-30 % of the projector's irradiance on the back wall, as
  # in a dimmed lab; raise it to study ambient robustness
  ambient_radiance_range_w_m2_sr_nm: [2.0e-05, 0.0002]
  # objects stay inside (1 - margin) of the half-FOVs
  frustum_margin: 0.08
  # wall/floor size relative to what just fills the views
  background_overscan: 1.3
  # placement attempts per object
  max_tries_per_object: 200
  # a key of synth.scene.layouts.LAYOUTS: room (wall + support), table, bin
  layout: room
  # object family -> relative weight (keys of synth.scene.families.OBJECT_FAMILIES)
  object_families: {primitive: 3.0, blob: 1.0, thin: 1.0, container: 1.0, box_stack: 1.0}
  # per-family parameters (e.g. mesh_folder: {folder: ...})
  family_params: {}
  # clutter: objects' bounding spheres may interpenetrate by this fraction of the sum of their
  # radii (0 = disjoint; meshes may then intersect)
  max_overlap: 0.0
  # bin layout: depth of the bin's inner bottom
  bin_bottom_z_m: [1.2, 1.4]
  # bin layout: bin width range (height = 0.75 width)
  bin_size_m: [0.4, 0.55]
  # bin layout: bin wall depth (along z)
  bin_depth_m: [0.2, 0.3]
  # P(Munsell) when not ColorChecker, else smooth random
  p_munsell: 0.5
  # P(dark albedo, max reflectance < 0.05)
  p_dark: 0.1
  # P(bright albedo, max reflectance 0.9-0.95)
  p_bright: 0.1
  # P(metal) per object
  p_conductor: 0.12
  # P(smooth mirror-like metal | metal)
  p_specular_given_conductor: 0.25
  # measured metals (Mitsuba IOR data)
  conductor_materials: [Al, Au, Cu, Ag, Cr]
  # rough-conductor GGX roughness
  conductor_alpha_range: [0.02, 0.4]
  # P(procedural two-reflectance texture)
  p_texture: 0.25
  # keys of synth.scene.textures.TEXTURE_MASKS
  texture_kinds: [checker, stripes, text, noise]
  # texture tile size (log-uniform)
  texture_period_m: [0.01, 0.1]
  # ambient/projector ratio of the camera's response (QE-weighted, summed over the channels) on a
  # white surface at the reference point (log-uniform; definition in synth.scene.lights): 0.02 a
  # dim lab, 0.3-0.5 a bright office, > 1 daylight from a window (the default stops at 0.5:
  # brighter ambient light needs more render.ambient_spp to keep its Monte Carlo noise below the
  # sensor's, see the README's noise budget); None: use ambient_radiance_range_w_m2_sr_nm for a
  # constant environment
  ambient_ratio_range: [0.02, 0.5]
  # depth of the ratio's reference point on the projector axis
  ambient_reference_z_m: 1.0
  # ambient setup -> weight (keys of synth.scene.lights.AMBIENT_SETUPS)
  ambient_setups: {constant: 2.0, window: 1.0, area: 1.0, spot: 1.0}
render:
  # samples per pixel, projector pass (per render)
  projector_spp: 16
  # samples per pixel, ambient pass (per render)
  ambient_spp: 16
  # Mitsuba sampler for the radiance passes. 'multijitter' (correlated multi-jittered) is the
  # default: 'ldsampler' draws every 2-D dimension from one scrambled (0,2) point set, only
  # permuted, which correlates the thin lenses' aperture samples with the pixel samples and biases
  # defocus (measured: a thin-lens projector's blur came out 25 % too weak)
  sampler: multijitter
  # sampler of the projector pass (None: 'sampler'). 'grid' (the non-jittered stratified sampler:
  # the strata's centres) with projector_filter 'box' integrates each pixel's footprint on a
  # fronto-parallel surface exactly, so the pass carries almost no Monte Carlo noise; only slanted
  # surfaces and curvature leave a small deterministic quadrature error
  projector_sampler: grid
  # path length in the projector pass (2 = direct light only, the default; 3 adds one
  # interreflection, at a cost in noise: measured on a sampled scene with glossy objects, 0.2 rad
  # of phase noise from the interreflections at 4 spp, against 0.016 rad for the direct light at
  # 64; see projector_indirect_spp)
  projector_max_depth: 2
  # with projector_max_depth > 2: render the interreflections apart, at this sample count (the
  # path tracer at projector_max_depth minus the path tracer at depth 2, same seed: the direct
  # light cancels exactly), and the direct light with the cheap direct integrator at
  # projector_spp; None: one path tracer at projector_spp for both
  projector_indirect_spp: null
  # emitter and BSDF samples (each, MIS-combined) per camera sample of the ambient pass's direct
  # light: more shadow rays per camera ray, where the ambient's Monte Carlo noise comes from (the
  # visibility of the environment and the area lights)
  ambient_light_samples: 1
  # path length in the ambient pass (2 = direct light only, the default: ambient interreflections
  # are a small, smooth term)
  ambient_max_depth: 2
  # how the projector pass is split into renders (synth.render.compile): 'primary' (3 per camera,
  # one per LED with a three-band film: each ray's four wavelengths stratified across the LED
  # line; the default), 'exact' (9 per camera, primary x channel: no spectral noise at all),
  # 'joint' (1 per camera, a 10-band film, one wavelength per LED line and ray: at speckle edges
  # which wavelength meets which sub-pixel position matters, 3x the phase error of 'primary' at
  # the same samples), 'factorised' (3 per camera; up to ~5 % bias on saturated colours) or
  # 'joint_factorised' (1 per camera, 4 bands; its factorisation bias, 0.015 rad of phase on
  # sampled scenes, exceeds the noise budget). Measured on 3 sampled scenes at 640x400 with a 4 x
  # 4 grid, phase against a converged reference: exact 0.0062 rad, primary 0.0076, joint 0.017
  projector_spectral: primary
  # how the ambient pass is split into renders: 'channel' (3 per camera, one per camera channel)
  # or 'joint' (1 per camera, a three-band film); see synth.render.compile
  ambient_spectral: joint
  # lookup of the projector pattern: 'box' (the exact average of the pixel-constant pattern over
  # the footprint of one sample's stratum, 0.5 fx_p/fx_c/sqrt(spp) projector px each side on a
  # fronto-parallel surface: the strata tile the camera pixel, so the pixel's integral is kept and
  # the cell edges no longer jump between samples; the default), 'nearest' (each projector pixel a
  # constant square: a point lookup) or 'bilinear' (the average over a one-projector-pixel box:
  # more blur)
  projector_filter: box
  # largest allowed GT check error (px): the left disparity reprojected into the right view, and
  # Mitsuba's own hit points against the pixel-centre rays of both views (on ill-conditioned
  # triangles: 16x their float32 error, see synth.render.ground_truth)
  gt_tolerance_px: 0.01
camera:
  sensor:
    # Exposure (integration) time, s: the fixed one, or the cap of auto exposure (the default: 50
    # ms at most).
    exposure_s: 0.05
    # Choose the exposure per frame from the linear passes, as a camera's auto exposure does, by
    # the auto_exposure_metering rule over the metering region (the projector-lit pixels, the GT
    # lit mask, where the caller gives it; else the frame), capped at exposure_s (then the gain
    # rises up to auto_gain_max). Deterministic in the passes, so sweeps reproduce it.
    auto_exposure: true
    # Metering rule, a key of METERING_RULES: 'lit_median' (the median raw pixel of the metering
    # region at auto_exposure_target of full scale, shortened so that at most
    # auto_exposure_max_saturated of the region reaches full scale: a mid-level target with a
    # highlight limit, as a machine-vision camera's 'target brightness' with a highlight priority)
    # or 'percentile' (the auto_exposure_percentile of the region's R, G, B signal at
    # auto_exposure_target: the earlier rule, 99th percentile at 0.8).
    auto_exposure_metering: lit_median
    # Percentile of the pixel signal that the 'percentile' rule meters.
    auto_exposure_percentile: 99.0
    # Metered statistic as a fraction of the full scale (the median for 'lit_median', the
    # percentile for 'percentile').
    auto_exposure_target: 0.45
    # 'lit_median': the largest fraction of the metering region whose mean signal may reach full
    # scale (the highlight limit; shot noise adds a little).
    auto_exposure_max_saturated: 0.01
    # Where the 'lit_median' highlight limit holds: 'output' (the default) in the raw frame and in
    # the delivered 8-bit image, whose white balance and CCM gains clip a channel before the
    # sensor does (each metered pixel's developed channels predicted from its noise-free signal;
    # measured before: 2-7 % of the lit pixels of im*.png clipped at a raw limit of 1 %), or 'raw'
    # (the sensor alone).
    auto_exposure_highlight: output
    # Auto gain: when the metered exposure exceeds the cap exposure_s, the analogue gain rises up
    # to this factor (4 = 12 dB, the default; the acA1920-40gc allows 24 dB) so that the metered
    # level is reached at the cap, as a machine-vision camera's gain auto after its exposure auto;
    # the ADC range then clips at full scale / gain (the gain_dn_per_e recorded in meta.json is
    # the raised one; gain_factor in auto_exposure). 1 = no auto gain. At the native-pitch mosaic
    # a native pixel collects 1/9 of a 1/3-scale bin's light, and the 50 ms cap leaves dark scenes
    # short of the target without it.
    auto_gain_max: 4.0
    # Anti-flicker: round the metered exposure down to a whole number of the projector's colour
    # cycles or frames (rig.projector.sequence), never fewer than one, so that a DLP colour
    # sequence delivers every primary in full; where one quantum is longer than the metered
    # exposure, the projector's LEDs are dimmed (a drive-independent scale of the emitted light,
    # common to both cameras; recorded as projector_led_scale) down to auto_exposure_led_min.
    # 'free': any exposure (the sequence then unbalances the primaries; an exposure under one
    # colour cycle is flagged in meta.json). Fixed exposures (auto_exposure off) are used as
    # given.
    auto_exposure_sync: projector_cycle
    # Lowest LED current (relative light of the projector) that the synchronised auto exposure may
    # set; below it one quantum overexposes and is recorded as such.
    auto_exposure_led_min: 0.01
    # Scale of the projector pass (projector power relative to render).
    projector_gain: 1.0
    # Scale of the ambient pass (ambient level relative to render).
    ambient_level: 1.0
    # Symmetric channel mixing c: each channel leaks c to each of the other two (rows sum to 1).
    # Mutually exclusive with crosstalk_matrix; None = no extra mixing.
    crosstalk: null
    # Full 3x3 channel mixing e_out = M e_in on (R, G, B) electrons (row = output channel).
    # Mutually exclusive with crosstalk.
    crosstalk_matrix: null
    # Fraction of each mosaic pixel's electrons leaking to its 4-neighbours (s/4 to each);
    # energy-preserving.
    spatial_crosstalk: 0.0
    # Colour filter layout.
    bayer_pattern: RGGB
    # Pitch of the colour filter array, the noise and the demosaic at rig.resolution_scale < 1
    # (synth.camera.pitch): 'native', the real camera's (each render pixel is a bin of b x b
    # native pixels, b = round(1/scale); the mosaic, the per-native-pixel EMVA noise and the
    # demosaic run at the native pitch and the ISP's linear output is area-downsampled to the
    # render grid, as a user downsamples a camera's output; raw*.png is the native mosaic) or
    # 'binned' (one Bayer pixel per render pixel of the bin's area: a big-pixel camera, the
    # behaviour before this option; cheaper). No effect at scale 1.
    mosaic_pitch: native
    # How mosaic_pitch='native' brings the render-pitch optical image to the native pitch, a key
    # of PITCH_UPSAMPLERS (each keeps every bin's mean): 'cubic' (bicubic, made bin-consistent by
    # back-projection), 'linear' or 'replicate' (each native pixel takes its bin's value).
    native_upsample: cubic
    # Saturation capacity, e-.
    saturation_e: 32400.0
    # Temporal dark noise σ_d, e- rms.
    dark_noise_e: 7.2
    # Mean dark current, e-/s (shot noise applies to it).
    dark_current_e_per_s: 5.0
    # Photo-response non-uniformity (gain), % rms.
    prnu_pct: 0.5
    # Dark-signal non-uniformity (offset), e- rms.
    dsnu_e: 1.0
    # Row fixed-pattern noise: one offset per sensor row, e- rms (a CMOS sensor's row drivers;
    # EMVA 1288 4.0 splits the DSNU into its row, column and pixel parts, and the spectrogram
    # shows it at zero horizontal frequency). A fixed pattern of the serial, like DSNU; 0 = none
    # (the default, so earlier datasets keep their bytes; Pregius-class sensors report a few
    # tenths of an e-).
    row_noise_e: 0.0
    # Column fixed-pattern noise: one offset per sensor column, e- rms (column amplifier/ADC
    # mismatch). A fixed pattern of the serial; 0 = none (the default).
    column_noise_e: 0.0
    # System gain K, DN/e-.
    gain_dn_per_e: 0.12589506172839507
    # Black level (offset) added before quantisation, DN.
    black_level_dn: 16.0
    # ADC bits; raw is clipped to 2^bits-1.
    bit_depth: 12
    # Shot-noise sampler: exact Poisson, or the normal approximation N(μ, μ) (about 5x faster;
    # indistinguishable above ~100 e-).
    shot_noise: poisson
    # Camera serial: the seed of the fixed patterns (PRNU, DSNU).
    serial: 0
    # False disables every random term (shot, dark noise, PRNU, DSNU) for noise-free studies;
    # quantisation, saturation and mean dark current stay.
    noise: true
  isp:
    # Demosaicing method, a key of DEMOSAICERS. The default is linear (like a machine-vision
    # camera's basic debayering): OpenCV's edge-aware 'ea' is not, and on a high-contrast speckle
    # (a gamma projector's) it shifted the mean R/G and B/G of a grey plane by 5 % (measured)
    demosaic: bilinear
    # White balance method, a key of WHITE_BALANCES.
    white_balance: illuminant
    # (g_R, g_G, g_B) for white_balance='fixed'.
    wb_gains: null
    # Colour correction, a key of CCMS.
    ccm: fitted
    # ColorChecker reflectances used for the CCM fit.
    ccm_chart: BabelColor Average
    # Renormalise the fitted CCM rows to sum to 1 (neutrals stay neutral).
    ccm_white_preserving: true
    # QE table (spectra/) used for WB and CCM fits.
    camera_qe: camera_qe_imx249_approx
    # Digital gain before the tone curve (1 = raw full scale -> 255).
    exposure_scale: 1.0
    # Tone curve, a key of TONE_CURVES. The default 'linear' is what a machine-vision camera
    # delivers unless its gamma is switched on (Basler: Gamma 1.0), and it keeps the 8-bit means
    # proportional to the light (the mean colour of a grey plane under the speckle is neutral);
    # 'srgb' gives display-referred images (through the concave curve, a speckle's 8-bit mean
    # colour then depends on each channel's modulation, up to 5 % on a grey plane under the
    # default projector, measured)
    tone: linear
    # Exponent of tone='gamma' (y = x^(1/gamma)).
    gamma: 2.2
  sensor_right: null
  isp_right: null
  # illuminant assumed by the 'illuminant' white balance and the fitted CCM: 'projector' (its full
  # white), 'ambient' (the scene's ambient illuminant) or a colour-science name
  wb_illuminant: projector
  # the lens (synth.rig.lens): model pinhole|thinlens, f_number, focus_distance_m, blur, chromatic
  # aberration, vignetting, distortion, rectification_error
  optics:
    # a key of CAMERA_LENS_MODELS: 'pinhole' (ideal) or 'thinlens'
    model: thinlens
    # working f-number N; sets the light collection (etendue π/(4N²)) and, with the thin lens, the
    # aperture radius f/(2N)
    f_number: 4.0
    # distance of the plane in focus (thinlens only), metres along the optical axis
    focus_distance_m: 0.75
    # lens transmittance (spectrally flat)
    transmittance: 0.9
    # blur each channel with the Airy pattern of its QE-weighted wavelengths at the f-number
    # (integrated over the pixel)
    diffraction: true
    # Gaussian aberration blur, sigma in NATIVE pixels (the lens does not change with
    # rig.resolution_scale), on axis at blur_f_number_ref (see blur_aperture_exponent,
    # blur_field_growth)
    blur_sigma_px: 0.35
    # f-number at which blur_sigma_px is quoted; at another f-number N the on-axis aberration blur
    # is blur_sigma_px x (blur_f_number_ref / N)^blur_aperture_exponent
    blur_f_number_ref: 4.0
    # how the aberration blur grows as the aperture opens, sigma ∝ N^-p (Seidel: spherical p = 3,
    # coma 2, astigmatism and field curvature 1; 0 = the same blur at every f-number)
    blur_aperture_exponent: 1.0
    # field dependence of the aberration blur: sigma(r) = sigma_axis (1 + g (r / r_corner)²), r
    # the radius in the ideal image (off-axis astigmatism, coma and field curvature grow with the
    # field; 0 = uniform)
    blur_field_growth: 0.5
    # lateral chromatic aberration: radial magnification of R, G, B relative to the nominal image,
    # parts per million (displacement at radius r = ppm·1e-6·r)
    lateral_ca_ppm: [300.0, 0.0, -350.0]
    # axial (longitudinal) chromatic aberration: where the image of R, G, B forms relative to the
    # sensor plane along the axis, µm (positive: behind the sensor, so the channel is focused
    # farther than focus_distance_m). Each channel gets its own focus distance in the depth
    # defocus (defocus='depth'; a pinhole has none, and the 'render' method does not model it)
    axial_ca_um: [6.0, 0.0, 6.0]
    # cos⁴ of the field angle in the light collection
    natural_vignetting: true
    # mechanical vignetting: fraction of light lost at the image corner (two-circle model: the
    # pupil clipped by the lens barrel)
    vignetting: 0.08
    # radius, as a fraction of the corner radius, where mechanical vignetting starts
    vignetting_onset: 0.6
    # Brown-Conrady (k1, k2, p1, p2), OpenCV convention, on normalised image coordinates; the
    # images are rectified with the calibration afterwards
    distortion: [-0.05, 0.02, 0.0001, -0.0001]
    # calibration error of this camera (see RectificationErrorConfig)
    rectification_error:
      # error of the calibrated camera rotation about the x, y, z axes (degrees); a rotation about
      # x (pitch) shifts the rectified image vertically by about f·tan(angle)
      rotation_deg: [0.0, 0.0, 0.0]
      # relative error of the calibrated focal length (0.001 = +0.1 %)
      focal_error: 0.0
    # how the thin lens's defocus is made: 'depth' (in the camera stage, from the GT depth: each
    # pixel's light spread over its circle of confusion, in depth layers; no Monte Carlo noise,
    # sweepable; approximate at occlusion edges), 'render' (Mitsuba's thinlens sensor: exact,
    # noisy, needs synth generate) or 'none'. The pinhole model has no defocus: 'depth' reads as
    # 'none' there, 'render' is refused
    defocus: depth
    # how defocus='depth' spreads the light, a key of DEPTH_DEFOCUS_METHODS: 'layered' (depth
    # layers composited front to back with their blurred coverage: a blurred foreground edge lets
    # the background show through, a sharp one hides a blurred background; the default) or
    # 'scatter' (each pixel spread over its circle of confusion without occlusion, the method
    # before 'layered': bands of ±30-37 % at depth edges)
    depth_defocus: layered
    # interpolation of the lens's own warp (lateral colour + distortion, ideal -> raw): 'spline3'
    # (scipy's interpolating cubic B-spline at exact positions: a spot's centroid moves by the
    # lateral colour exactly), 'opencv_cubic' (cv2.remap with float32 maps, positions to 1/32 px:
    # about 20x faster, 0.8 % RMS of the image and 0.016 rad of phase from 'spline3' on the
    # full-resolution plane, X or 'opencv_lanczos4' (5x faster, 0.4 %, 0.008 rad). Measured by
    # `python -m synth.bench.optics warp`
    warp_interpolation: spline3
    # interpolation of the rectification remap (OpenCV), as the user's stereo pipeline would run
    # it
    rectify_interpolation: linear
  # the right camera's lens; None = the left's
  optics_right: null
ppn:
  # Phase decoder, a key of PHASE_DECODERS.
  decoder: standard
  # Mask threshold on the modulation M: pixels with M < threshold are masked. In the units of the
  # linear input (1.0 = full scale for the ISP's linear output) with
  # modulation_threshold='absolute', or a fraction of the image's max M with 'relative'.
  min_modulation: 0.01
  # How min_modulation is read.
  modulation_threshold: absolute
  # 8-bit encoding, a key of ENCODINGS.
  encoding: cos_sin_mod
  # Modulation mapped to 255 by the encodings. 0.5 is the largest M a three-step signal in 0..1
  # can have (a = b = 0.5).
  modulation_full_scale: 0.5
  # Tone curve to undo before decoding: 'linear' when the input is already linear (the ISP's
  # linear output); 'srgb'/'gamma' for tone-mapped 8-bit images (e.g. real captures). Integer
  # input is scaled by its dtype's max first.
  inverse_tone: linear
  # Exponent of inverse_tone='gamma'.
  gamma: 2.2
  # What synth generate decodes: 'isp_linear', the ISP's float linear output (before its tone
  # curve and the 8-bit quantisation); 'image_u8', the camera's 8-bit output image (im*.png) with
  # the ISP's tone curve inverted (inverse_tone and gamma are then the ISP's), as a real capture
  # is decoded, so that an RGB input and a PPN input carry the same developed camera output at the
  # same bit depth.
  source: isp_linear
export:
  # proj{0,1}.exr / amb{0,1}.exr for re-processing (sweeps)
  write_linear_passes: true
  # store the projector pass split by primary (layers primary_r, primary_g of proj*.exr), so that
  # sweeps can vary the DLP colour sequence and the per-primary gains
  write_projector_primaries: true
  # how proj*.exr stores the split by primary (synth.io.passes.PRIMARY_SPLITS): 'shares' (two
  # one-channel layers, each primary's light summed over the camera channels; a channel's light is
  # split in proportion, exact where the reflectance is constant across each LED line, and the
  # split always sums to the pass: 5 channels instead of 9) or 'channels' (two RGB layers, exact)
  primary_split: shares
  # how the linear passes are stored (synth.io.passes.PASS_ENCODINGS), always in the unit the
  # files' headers name (1e16 photons s^-1 m^-2 sr^-1): 'half_noise_matched' (float16 rounded to
  # the coarsest step whose error stays within pass_noise_fraction of the camera's temporal noise:
  # about a fifth fewer bytes), 'half' (float16, 0.05 % precision) or 'float32'; the images are
  # developed from the stored values either way, so sweeps reproduce them bit for bit
  pass_encoding: half_noise_matched
  # pass_encoding 'half_noise_matched': the RMS rounding error of a stored pass value as a
  # fraction of the camera's temporal noise at the dataset's exposure cap (shot and dark noise)
  pass_noise_fraction: 0.1
  # normal{0,1}.exr
  write_normals: true
  # raw{0,1}.png, the 16-bit Bayer mosaic
  write_raw: true
  # ppn{0,1}.png/.exr, the phase pre-normalized images
  write_ppn: true
  # precision of ppn{0,1}.exr: 'half' (float16: the phase to 2^-9 rad = 0.002 rad near ±π, 15x
  # below the sensor's phase noise; a third of the bytes) or 'float32'
  ppn_exr_precision: half
  # train:val:test, per block of their sum
  split_ratios: [6, 2, 2]
  # calib.txt ndisp is rounded up to a multiple of this
  ndisp_multiple: 16
