# Processor parameters of algorithm #5 -- ours: #4 with the direction-opponent output (a still camera reads no motion)
# (core/presets.py; not the paper's). GENERATED from the parameter schema
# (ttimpact_ros/core/schema.py, ttimpact_ros/processing/processor_schema.py) by
#   ttimpact params --yaml --algorithm 5
# Do not edit by hand: change the schema and run `ttimpact params --write-config`.
# Use: processor_node --ros-args --params-file config/algorithm5.yaml
# Values: #4's tuned values with nl_semisat 0.001 (core/presets.py), tuned on the paper grid by `ttimpact tune --algorithm 4 --grid paper --optimizer cma --generations 100 --popsize 8 --sigma0 0.05 --seed 1 --contrast-limit 1.6 --max-minutes 35` (6 generations, 49 evaluations, 36 min): Gadj -15.06 -> 2.191.
processor_node:
  ros__parameters:
    # --- node ---
    # the algorithm whose preset supplies the pipeline defaults: the paper's #1-#4 (docs/algorithm.md section 3) or our #5 (#4 with the opponent output; core/presets.py); one of 1, 2, 3, 4, 5 (read-only)
    algorithm: 5
    # receptive fields '[kind/]name:azimuth_deg:elevation_deg:width_px:height_px' (REP-103 azimuth, 36 x 180 working-image pixels); one estimate each. Default: the ring of 16 6 x 12 windows on the horizon every 22.5 deg, read by the interpolation readout, and the frontal looming field looming/ahead:0:0:16:8; the energy readout's calibration holds the paper's 2 x 8 windows (left:90:0:2:8; config/processor_energy.yaml); string array
    receptive_fields: ["right157:-157.5:0:6:12", "right135:-135:0:6:12", "right112:-112.5:0:6:12", "right:-90:0:6:12", "right67:-67.5:0:6:12", "right45:-45:0:6:12", "right22:-22.5:0:6:12", "front:0:0:6:12", "left22:22.5:0:6:12", "left45:45:0:6:12", "left67:67.5:0:6:12", "left:90:0:6:12", "left112:112.5:0:6:12", "left135:135:0:6:12", "left157:157.5:0:6:12", "rear:180:0:6:12", "looming/ahead:0:0:16:8"]
    # fields whose azimuth lies within this angle of the heading (0) or the tail (180) report NaN / UNKNOWN / confidence 0: translational flow ~ sin(angle) vanishes there. 20 (#5's interpolation readout): only the ring's front and rear; the paper's #1-#4 and the energy readout (config/processor_energy.yaml) keep 30, where their curves lose the range to the optical scaling's offset os_offset; [0, 90] deg
    min_flow_angle_deg: 20.0
    # input image kind: 'annular' full sensor frames are unwrapped with the lens calibration; 'panoramic' frames are resampled to 36 x 180; 'auto' picks annular when the size matches the lens calibration; one of auto, panoramic, annular
    input_mode: "auto"
    # lens calibration YAML for annular input ('' = config/lens.yaml); string (read-only)
    lens_file: ""
    # image_transport name of the input: 'raw' = sensor_msgs/Image on camera/image_raw; 'compressed' = sensor_msgs/CompressedImage (JPEG, PNG) on camera/image_raw/compressed; one of raw, compressed (read-only)
    image_transport: "raw"
    # significant bits of 16-bit input (mono16, rgb16, bayer_*16, 16-bit PNG, ...; 12: data in 0..4095, as the paper's sensor); [8, 16] bit
    mono16_bits: 12
    # frame rate assumed for the first frame after a (re)start, when no interval is known; [1, 10000] Hz
    nominal_rate_hz: 100.0
    # a stamp jump forward longer than this (or backwards by more than this) restarts the pipeline; a smaller backwards step or a repeated stamp rejects the frame; [0.01, 10] s
    max_frame_gap_s: 0.5
    # time constant of each receptive field's temporal integration before the calibration (first-order low-pass; 0 = off; ours, not the paper's): averages the sensor noise out of the energy so that longer times can be told from none; a calibration holds only for the value it was fitted with (the shipped files: 0; config/calibration_algorithm5_tau02.yaml: 0.2); [0, 5] s
    field_tau_s: 0.0
    # how a receptive field's seconds are read: 'interpolation' (the default; ours) = the image speed by gradient interpolation on the log intensity (interp_signal), seconds = |sin(azimuth)| / speed from the geometry, no fitted curve (core/interpolation.py; looming fields keep the energy and their curve); 'energy' = the pipeline's motion energy through the calibration curve for every field (eq. 18/19; the paper's, and the default of the paper's algorithms #1-#4, with the 2 x 8 ring); one of energy, interpolation
    readout: "interpolation"
    # readout 'interpolation': frames between the two images compared; [1, 100] frame
    interp_gap_frames: 5
    # readout 'interpolation': time constant of the low-pass of the least-squares products, per pixel of the (world-fixed, when derotating) image (0 = off); [0, 5] s
    interp_tau_s: 0.2
    # readout 'interpolation': standard deviation of the Gaussian blur before the gradients (0 = none; the matched filters smooth as well, and 1 px cost the design drives 0.13 of their frames within 25 %: docs/bias.md); [0, 5] px
    interp_blur_px: 0.5
    # readout 'interpolation': the spatial derivative pair. 'matched' (the default) = Farid & Simoncelli's matched 5-tap filters with the two-frame difference's sampling error undone: unbiased on a texture of known speed (within 2 %; the rail families within 3 %); 'central' = the central difference on I_x, no prefilter on I_t: it overstates the speed of fine texture (the rail families read 12-20 % short), the default until the parts and the log intensity (docs/bias.md); one of central, matched
    interp_derivative: "matched"
    # readout 'interpolation': the image compared. 'log_intensity' (the default) = the log of the photoreceptor's input, less the image's mean, on which brightness constancy holds (a still texture reads still, a change of illumination is an offset the mean removes); 'photoreceptor' = the photoreceptor's output, whose adaptation leaves a texture that moved and stopped decaying in place, which reads as motion for about a second (docs/bias.md); one of photoreceptor, log_intensity
    interp_signal: "log_intensity"
    # readout 'interpolation': each window's columns split into this many parts, each solved alone beside the whole window; the field reports the fastest approach among those that pass interp_min_t, so a window that mixes a near surface with the background behind it reads the near one rather than a mean of both (1 = the whole window only; docs/bias.md); [1, 16]
    interp_subwindows: 2
    # readout 'interpolation': a window's part (interp_subwindows) counts only from this times interp_min_t (the fastest of several estimates is more often noise than one is; 1 = the same gate as the whole window); [1, 10]
    interp_part_t_factor: 1.0
    # readout 'interpolation': leave out the pixels whose gradient lies within about 18 deg of the vertical (|I_x| < |I_y| / 3): the readout models horizontal motion only, and a near-horizontal edge that moves vertically (a wall's base line on the floor as the camera approaches) reads as a fast horizontal motion (the aperture problem; docs/bias.md); bool
    interp_skip_horizontal_edges: true
    # readout 'interpolation': the low-pass's time constant at a pixel whose gradient has left (its largest I_x^2 within two columns below interp_release_ratio times its low-passed I_x^2), so that a near edge that swept through a window of plain surface stops outweighing the surface's own faint gradients (0 = off: interp_tau_s everywhere; docs/results/closed_loop.md, 'A gradient that has left'); [0, 5] s
    interp_release_tau_s: 0.05
    # readout 'interpolation', with interp_release_tau_s > 0: a pixel's gradient counts as gone when its neighbourhood's I_x^2 falls below this share of its low-passed I_x^2; [0, 1]
    interp_release_ratio: 0.1
    # readout 'interpolation': smallest t statistic |speed| / standard error for a field to report motion; below it the field reads +inf (no evidence of an approach). The standard error counts each of the window's pixels once, not the low-pass's frames: it says how consistently the window moves more than how well its speed is known (an oblique or distant surface reads its speed well at t 0.5-2); 1 keeps a still, dark, noisy camera CLEAR (docs/results/closed_loop.md, 'The t gate'); [0, 100]
    interp_min_t: 1.0
    # how looming fields read their seconds: 'energy' = their motion energy through the calibration curve; 'expansion' (ours) = the image's scaling about the heading over 0.1-0.4 s on the photoreceptor's input, seconds = baseline / (scale - 1), UNKNOWN where the window's texture is near the noise or too weak to see an approach at level_warning_s (processing/frontal.py); one of energy, expansion
    frontal_readout: "energy"
    # frontal_readout 'expansion': smallest t statistic rate / standard error for an approach; below it the field reads +inf, or UNKNOWN where even a warning-level approach would not have passed; [0, 100]
    frontal_min_t: 4.0
    # frontal_readout 'expansion': time constant of the low-pass of each looming field's rate (0 = off); [0, 5] s
    frontal_tau_s: 0.2
    # frontal_readout 'expansion': also fit the left and right halves of each looming window and report the fastest approach a part claims (a thin near obstacle is not averaged with the far background); bool
    frontal_halves: false
    # a looming field whose window's RMS contrast (standard deviation / mean of the input image there) falls below this reads WARNING with NaN seconds: a surface without texture fills the view ahead and no motion can be measured on it (0 = off); [0, 1]
    blank_contrast: 0.035
    # ring fields within this angle of the heading also read WARNING with NaN seconds while their window's RMS contrast is below blank_ring_contrast (0 = the looming field only); [0, 180] deg
    blank_ring_deg: 45.0
    # the contrast below which those ring fields read blank (0 = blank_contrast); their 6 x 12 px windows reach a plain wall's contrast nearer than the looming window does; [0, 1]
    blank_ring_contrast: 0.028
    # the blank-view rules measure the contrast from the top of each window down to the image's lowest row: a plain wall covers those rows only once it is nearer than the floor line the lowest row sees (camera height / tan(15 deg), 1.3 m at 350 mm), while the window alone is covered from much farther (3.3 m for the looming window); bool
    blank_to_floor: false
    # a blank view reads MONITOR instead of WARNING while the camera is still: the interpolation readout sees texture in some read window and motion in none (every t below interp_min_t) and the yaw (when given) turned by at most 1 deg/s over the last 0.5 s. A still camera cannot hit the wall; moving, the rule warns again as soon as the readout sees the motion; bool
    blank_needs_motion: false
    # time after a (re)start over which confidence ramps from 0 to 1 (adaptation settles); [0, 600] s
    warmup_s: 2.0
    # time to impact at or below which level = ALERT; [0, 1000] s
    level_alert_s: 1.0
    # time to impact at or below which level = WARNING (>= level_alert_s); [0, 1000] s
    level_warning_s: 2.0
    # time to impact at or below which level = MONITOR (>= level_warning_s); [0, 1000] s
    level_monitor_s: 5.0
    # a field reads WARNING or ALERT only once its raw level has stayed at WARNING or above this long (until then MONITOR, its seconds as measured): flickers of a few frames do not turn the robot (0 = off, every raw level passes; processing/estimation.py LevelConfirmation); [0, 1] s
    level_confirm_s: 0.04
    # energy -> time calibration: 'auto' = the fitted file shipped for the algorithm (config/calibration_algorithm<N>.yaml), a path = that calibration YAML, '' = the calibration.* parameters (a placeholder unless set to a fit); receptive fields the file does not name report UNKNOWN; string
    calibration_file: "auto"
    # eq. 18 lower asymptote A; [-1e+06, 1e+06] energy
    calibration.A: 0.0
    # eq. 18 upper asymptote K; [-1e+06, 1e+06] energy
    calibration.K: 1.0
    # eq. 18 growth rate B (negative: energy falls with time to impact); [-100, 100]
    calibration.B: -1.5
    # eq. 18 constant C (>= 0); [0, 1e+06]
    calibration.C: 1.0
    # eq. 18 scale Q; [1e-12, 1e+12] (log)
    calibration.Q: 0.19245
    # eq. 18 asymmetry V; [1e-06, 1000] (log)
    calibration.V: 1.0
    # longest calibrated time to impact: longer estimates, and energies below the curve there, are reported as +inf (nothing approaching); [0.01, 10000] s
    calibration.max_tti_s: 10.0
    # remove the camera's own rotation from the flow (core/derotation.py) with a measured yaw rate (the camera's axis vertical): a turn then no longer reads as an approach on one side. 'odom' = nav_msgs/Odometry twist.angular.z on odom_topic; 'imu' = sensor_msgs/Imu angular_velocity on imu_topic, through the imu_mount_* rotation, its bias learnt while still (processing/gyro.py); 'auto' = both, each frame's turn from the IMU while it is fresh, else the odometry; 'none' = no compensation; one of none, odom, imu, auto (read-only)
    rotation_source: "none"
    # the former spelling of rotation_source 'odom' (true with rotation_source 'none' compensates from odometry, with a warning); set rotation_source instead; bool (read-only)
    yaw_compensation: false
    # nav_msgs/Odometry whose twist.angular.z gives the yaw rate (rotation_source 'odom', 'auto'); string (read-only)
    odom_topic: "/odom"
    # rotation from odometry: an image stamp this long after the newest odometry sample is not covered by it (no compensation for that frame, counted as frames_uncompensated, unless the IMU covers it); [0, 10] s
    max_odom_age_s: 0.2
    # sensor_msgs/Imu whose angular_velocity gives the yaw rate (rotation_source 'imu', 'auto'); string (read-only)
    imu_topic: "/imu/data"
    # rotation from the IMU: an image stamp this long after the newest IMU sample is not covered by it (as max_odom_age_s); [0, 10] s
    max_imu_age_s: 0.1
    # the IMU frame's orientation in the camera frame (REP-103 body axes, z along the lens axis) as fixed-axis roll, pitch, yaw (URDF <origin rpy>, tf2 setRPY; the transform camera -> imu): roll about x (180 = mounted upside down); [-180, 180] deg (read-only)
    imu_mount_roll_deg: 0.0
    # the IMU mounting's pitch about the camera's y axis (see imu_mount_roll_deg); [-90, 90] deg (read-only)
    imu_mount_pitch_deg: 0.0
    # the IMU mounting's yaw about the camera's z axis (see imu_mount_roll_deg; alone it does not change the yaw rate); [-180, 180] deg (read-only)
    imu_mount_yaw_deg: 0.0
    # rotation from the IMU: span of recent samples that decides whether the camera is still (the gyro bias is learnt only then); [0.05, 60] s (read-only)
    gyro_still_window_s: 1.0
    # the rate's largest standard deviation over gyro_still_window_s that counts as still: above the gyro's white noise per sample (noise density x sqrt(sample rate): 0.07 rad/s for 0.005 rad/s/sqrt(Hz) at 200 Hz), below a changing turn; [0.0001, 10] rad/s (read-only)
    gyro_still_std_rad_s: 0.15
    # the largest mean rate over gyro_still_window_s that can be bias (0.035 = 2 deg/s); a faster one is a turn. A steady turn slower than this, held longer than the window, cannot be told from bias by a gyro alone; [0.0001, 1] rad/s (read-only)
    gyro_max_bias_rad_s: 0.035
    # time constant (of still time) over which older still samples are forgotten in the bias estimate: follows a bias drifting with temperature; [0.1, 100000] s (read-only)
    gyro_bias_tau_s: 60.0
    # publish the LPTC map on tti/lptc (32FC1); bool
    publish_lptc: true
    # publish every pipeline stage on tti/stages/<stage> (32FC1, debugging); bool
    publish_stages: false
    # period of /diagnostics; [0.1, 60] s (read-only)
    diagnostics_period_s: 1.0
    # --- pipeline: pipeline ---
    # wrap the image horizontally (360 deg panorama); false = paper's border rule (eq. 10-12); bool
    wrap_columns: true
    # run the photoreceptor stage (3.2.1); bool
    photoreceptor_enabled: true
    # run the lamina monopolar cell stage (3.2.2); bool
    lamina_enabled: true
    # apply the ideal spatial high-pass before the EMD delay arm (3.2.3); bool
    emd_highpass_enabled: true
    # divide EMD energies by the optical scaling maps alpha, beta (eq. 6-9); bool
    optical_scaling_enabled: true
    # MLI contrast adaptation (eq. 10-12); bool
    contrast_adaptation_enabled: true
    # MLI motion adaptation (3.2.4); bool
    motion_adaptation_enabled: true
    # MLI nonlinearity adjustment (3.2.4); bool
    nonlinearity_enabled: true
    # --- pipeline: photoreceptor ---
    # time constant of the phototransduction low-pass; [0.001, 0.1] s (log)
    pr_tau_s: 0.007968733870863044
    # time constant of the luminance adaptation state (semi-saturation follows it); [0.01, 20] s (log)
    pr_adapt_tau_s: 0.5331263150992583
    # Naka-Rushton exponent of the compression (dynamic gamma); [0.1, 4]
    pr_exponent: 0.9115648305312725
    # semi-saturation as a multiple of the adaptation state; [0.05, 20] (log)
    pr_semisat_scale: 0.5357003287818735
    # dark-noise floor added to the adaptation state (high gain in the dark); [1e-06, 0.5] intensity (log)
    pr_dark_level: 0.0017226897365858343
    # FWHM of a spatial Gaussian pooling of the input before phototransduction (0 = off; ours, not the paper's): spatial summation, which trades acuity for signal as insects do in dim light, averages out the per-pixel sensor noise the EMD's correlation would square; [0, 30] px
    pr_pool_fwhm_px: 0.0
    # --- pipeline: lamina ---
    # time constant of the relaxed temporal high-pass; [0.001, 10] s (log)
    lmc_tau_s: 0.16724994540682336
    # DC fraction the relaxed temporal high-pass lets through (1 - g); [0, 1]
    lmc_temporal_residual: 0.18275334688773343
    # FWHM of the spatial surround of the centre-surround high-pass; [0.5, 30] px (log)
    lmc_surround_fwhm_px: 4.237134823413709
    # weight of the surround subtracted from the centre; [0, 1]
    lmc_surround_weight: 0.9657798875618294
    # linear output gain before clipping to [-1, 1]; [0.01, 1000] (log)
    lmc_gain: 2.637986865532735
    # --- pipeline: emd ---
    # time constant of the EMD delay-arm low-pass; [0.005, 1] s (log)
    emd_tau_s: 0.04127258571936966
    # FWHM of the Gaussian whose subtraction forms the ideal (zero-DC) spatial high-pass; [0.5, 30] px (log)
    emd_hp_fwhm_px: 2.759741928873835
    # the undelayed arm also sees the high-passed signal (false: it sees the LMC output); bool
    emd_hp_undelayed: true
    # --- pipeline: mli ---
    # flat offset C of the optical scaling maps (eq. 6, 9); [0.01, 1]
    os_offset: 0.15
    # contrast-adaptation intensity source: 1 PR adaptation state, 2 PR output, 3 LMC output, 4 EMD delay arm; one of 1, 2, 3, 4
    ca_source: 4
    # divisor of eq. 12: 'source' mean |I| of the source image (eq. 12 as printed), 'luminance' mean PR adaptation state (global luminance), 'none' (sources 2-4 already carry the PR's luminance normalisation); one of source, luminance, none
    ca_normaliser: "none"
    # FWHM sigma_G of the contrast map's spatial Gaussian; [0.5, 60] px (log)
    ca_fwhm_px: 3.499571297818436
    # cut-off f_c of the contrast map's temporal low-pass; [0.01, 50] Hz (log)
    ca_cutoff_hz: 1.6485207121064385
    # Naka-Rushton semi-saturation of the contrast gain (contrast above it is attenuated); [1e-06, 1000] (log)
    ca_semisat: 0.001312776012484844
    # Naka-Rushton exponent of the contrast gain (2 cancels the EMD's contrast squaring); [0.1, 6]
    ca_exponent: 1.9312464780492389
    # FWHM of the motion-adaptation map's spatial Gaussian; [0.5, 90] px (log)
    ma_fwhm_px: 6.221282403106871
    # cut-off of the motion-adaptation map's temporal low-pass; [0.01, 50] Hz (log)
    ma_cutoff_hz: 0.7619561557226501
    # Naka-Rushton semi-saturation of the motion gain (motion above it is attenuated); [1e-09, 1000] (log)
    ma_semisat: 0.00015168851065299282
    # Naka-Rushton exponent of the motion gain; [0.1, 6]
    ma_exponent: 0.43662597101831646
    # 'magnitude': |(E_h / alpha, E_v / beta)| (eq. 9, the paper); 'opponent' (ours, not the paper's): that magnitude signed by whether the scaled horizontal motion agrees with forward translation (flow towards REAR), so uncorrelated sensor noise averages to zero in the LPTC instead of adding a positive floor, and motion the other way reads as receding; one of magnitude, opponent
    mli_output: "opponent"
    # exponent k of the nonlinearity adjustment (k > 1 per Skelton et al. 2019); [0.1, 6]
    nl_exponent: 0.7625887568775414
    # operating point (semi-saturation) of the nonlinearity adjustment; [1e-09, 1000] (log)
    nl_semisat: 0.001
    # --- pipeline: lptc ---
    # FWHM of the LPTC spatial pooling Gaussian; [0.5, 60] px (log)
    lptc_fwhm_px: 1.7009166910079512
    # cut-off of the LPTC temporal low-pass; [0.5, 50] Hz (log)
    lptc_cutoff_hz: 4.823322955569277
