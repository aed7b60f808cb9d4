# hzd_drake/config/sensors.yaml without the insole's moving average: average_scans 1 (shipped:
# 32, the paper's hardware). The 32-scan average delays the insole by 31 ms, and the stiff QP of
# examples/stiff_controller.yaml needs the undelayed moment (docs/findings.md §6).
# Sensor, domain-tracker and safety parameters of the AMPRO3 stations (paper §V), loaded by
# hzd_drake.sensors.load_config (every key required, values range-checked). Every value states
# its source; "estimate" marks a value the paper and its references do not give.
encoders:
  # ELMO Gold Solo Whistle drives report the incremental encoders (paper §V). Joint-side
  # resolution, estimate: 1000-line motor encoder, x4 quadrature, ~100:1 pulley + harmonic drive.
  counts_per_rev: 400000
  # Drive sampling/report period, estimate; also the differencing interval of the reported rate
  # (the drive differences its position counts; no further filtering is modelled).
  period_s: 0.001
imu:
  # Yost Labs 3-Space IMU on the iWalk (paper §V). Rate, noise and bias: estimates in the
  # range of the 3-Space datasheet (orientation ~0.5 deg dynamic, gyro noise ~0.3 deg/s rms);
  # the velocity is the (drifting) estimate the paper's "velocity" implies, estimate.
  period_s: 0.004
  pitch_noise_rad: 0.005
  pitch_rate_noise_rad_s: 0.005
  velocity_noise_m_s: 0.02
  pitch_bias_rad: 0.002
  pitch_rate_bias_rad_s: 0.001
  seed: 11
load_cell:
  # SRI M3564F through the M8131 conditioner (paper §V). Sampling by the BeagleBone ADC and
  # noise, estimates (datasheet class: ~0.1 % of a 2 kN / 100 N·m full scale).
  period_s: 0.001
  force_noise_n: 1.0
  moment_noise_nm: 0.05
  seed: 12
insole:
  # Tactilus SP049 scanned by an UP Board (paper §V); each scan is smoothed by a 3x3 Gaussian
  # (spatial, force-preserving: not modelled) and a 32-scan moving average (notes/anchors.md),
  # which is the lag modelled here. Scan period and per-scan noise: estimates.
  scan_period_s: 0.002
  average_scans: 1
  force_noise_n: 5.0
  moment_noise_nm: 0.5
  seed: 13
prosthesis_tracker:
  # Runs in the 111 Hz BeagleBone loop (paper §V). Thresholds and timings: estimates.
  period_s: 0.009009009009009009
  on_n: 60.0          # heel / toe counts as loaded above this share of F_gz ...
  off_n: 25.0         # ... and as unloaded below this one (hysteresis)
  unload_fraction: 0.6  # rhl -> lhs: F_gz below this fraction of the stance peak
  lts_fraction: 0.19  # lts -> lhl: lts lasts 19 % of the stride (DESIGN §4 phase split)
  nominal_stride_s: 1.1  # stride time until one is measured, estimate for slow walking
  debounce_s: 0.009   # a proposed domain must persist this long (2 ticks) ...
  min_dwell_s: 0.03   # ... and the current one must have lasted this long
true_tracker:
  # Ground-truth tracker on the plant's contact forces (simulation only).
  period_s: 0.001
  on_n: 10.0
  off_n: 2.0
  debounce_s: 0.003
  min_dwell_s: 0.01
thigh_phase:
  # The device's phase from its thigh IMU (hzd_drake/thigh_phase.py; closed_loop thigh_phase,
  # `--thigh-phase`): not the paper's, which reads the foot contacts. Measured, not tuned per
  # subject (docs/findings.md §6): a Gauss-Newton step toward the gait's (pitch, rate) loop.
  gain_per_s: 3.0          # share of the step taken per second (3: ~1/3 s to lock)
  rate_gain_per_s2: 1.0    # the pace estimate's gain
  max_step_s: 0.05         # bound on one tick's step
  regularization: 0.01     # rad²/s², keeps the step small where the loop is flat
  rate_bounds: [0.7, 1.3]  # the wearer's pace relative to the gait's
  acquire_window_s: 0.05   # two consecutive samples' nearest gait times agree this well: lock
safety:
  # Hardware station safety layer (notes/anchors.md: watchdog, clamps, slew limits).
  period_s: 0.001
  missed_messages: 2      # a stream is stale after this many of its periods without news
  torque_limit_nm: [140.0, 160.0]  # knee, ankle: the URDF effort limits (MyoSuite OSL scale)
  slew_nm_per_s: 5000.0   # estimate: 45 N·m per 111 Hz tick, above human torque rise rates
  fault_damping_nm_s_per_rad: 2.0  # damped mode on a fault while the encoders are fresh
  max_abs_rate_rad_s: 40.0  # … and their rates plausible (the controller's max_abs_rate); else zero
socket:
  # The wearer–device interface: the iWalk's straps and padding on the bent shank, as a planar
  # bushing between thigh and socket link (model.Model(socket=...)); 0 welds them. Estimates:
  # soft tissue under a socket, tens of kN/m and a few kN·m/rad; damping ratio ~0.5 with the
  # 6 kg prosthesis (0.5 kg·m² about the socket).
  stiffness_n_per_m: 0.0
  damping_n_s_per_m: 0.0
  stiffness_nm_per_rad: 0.0
  damping_nm_s_per_rad: 0.0
