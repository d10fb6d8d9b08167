# washout_ros: one vehicle, one occupant, the default mid-size platform.
# A ROS 2 parameter file: `--ros-args --params-file config/washout.yaml` for the nodes, and
# `--params-file` for the offline tools (washout_replay, optimizer). Floats keep a decimal point
# (ROS rejects an integer for a double parameter). SI units, REP-103 axes (x forward, y left,
# z up), radians.
/**:
  ros__parameters:
    # Washout position r_w: vehicle body frame, metres from the vehicle CG (eq. 5). The
    # optimizer finds a better one; this default is the common washout position.
    washout_position: [0.2, 0.0, -0.3]    # default: the platform centre (cabin below)
    gravity_m_s2: 9.80665

    # The complete classical washout (eqs. 1-4; washout_ros/core/washout.py). Per axis [x, y, z]
    # unless stated. Gravity handling and pivot (README, "Decisions where the paper is loose"):
    gravity_mode: reid_nahon    # paper: the linear form of eqs. 1-4 (cues a vehicle's tilt twice)
    pivot_mode: washout_point   # paper: the platform rotates about its own centre (step 5)
    # HOW THESE VALUES WERE TUNED: `python bench/tune_default.py --evals 2500 --seed 2` (the
    # package's simulate() and ACPSO) on fig6 and the bundled realistic manoeuvres launch_brake,
    # lane_change and slalom_rough, with this cabin and the SPAAG's (drive task). Objective: the
    # worst plus half the mean of the driver's specific-force MSE ratio to a platform standing
    # still, plus penalties for angular-velocity error above standing still's, for the limits
    # cutting more than 2 % of any manoeuvre, and for a design envelope (5 m/s^2 braking, then
    # ISO 4138 steady cornering with its yaw rate) leaving the workspace. Tilt rate at most
    # 4 deg/s (Groen & Bles 2004: up to about 3 deg/s goes unnoticed; the paper's ref. 16
    # uses 5). The held-out manoeuvres (double_lane_change, brake_in_curve, motorway_rough)
    # were never seen; bench/cueing_quality.py reports both. The classical Reid & Nahon tuning
    # this replaced (scales 0.6, translational high-pass at 2.5 rad/s, 3 deg/s tilt) was worse
    # than standing still on the lane change and the slalom.
    translation:
      scale: [0.1059, 0.1, 0.5871]
      cutoff_rad_s: [1.0, 4.309, 4.316]    # omega_n of the 2nd-order high-pass (eq. 1); x: the
                                            # tuner's 0.3 sat on its bound where fidelity is
                                            # flat; 1.0 feels the same (to 1e-3 of the ratio)
                                            # with 0.03 m peak surge on fig6 instead of 0.2 m
      damping_ratio: [1.0, 1.0, 1.0]
      break_rad_s: [0.1, 0.1, 0.1]         # omega_b of the 1st-order high-pass (eq. 1);
                                            # the tuner's 0.077, rounded up so that a 10 s
                                            # bag can be evaluated
      limit_m_s2: [0.3579, 0.3362, 5.943]  # soft input limit L tanh(u/L) (0: none)
    tilt:                                   # tilt coordination, [x -> pitch, y -> roll]
      scale: [0.2467, 0.1556]              # gain on the low-passed specific force
      cutoff_rad_s: [6.84, 8.0]            # 2nd-order low-pass (eq. 2)
      damping_ratio: [1.0, 1.0]
      max_angle_rad: [0.1908, 0.1889]      # about 11 deg
      max_rate_rad_s: [0.04032, 0.06981]   # 2.3 and 4.0 deg/s
      max_acceleration_rad_s2: [0.5555, 0.6981]   # 32 and 40 deg/s^2
    rotation:                               # [roll, pitch, yaw] rates
      scale: [1.0, 0.892, 0.0007067]       # yaw is left to the visuals (see README)
      cutoff_rad_s: [0.6207, 3.999, 2.699] # 2nd-order high-pass (eq. 4)
      damping_ratio: [1.0, 1.0, 1.0]
      limit_rad_s: [0.5619, 0.5387, 0.02]  # soft input limit L tanh(u/L) (0: none)
    transfer:
      angular_acceleration_cutoff_hz: 20.0  # band-limited derivative of the gyro (eq. 5)

    # Cueing method of washout_filter: classical (the filter above) or mpc (model predictive
    # cueing, washout_ros/core/mpc.py; README, "Model predictive cueing"). The MPC takes the
    # tilt rate limits above as its perception thresholds. Its values below are the code's
    # defaults, tuned for this platform on the same tuning set with the constant prediction.
    method: classical
    mpc:
      control_period_s: 0.02               # a solve every 20 ms; the output follows every sample
      horizon_s: 1.4
      horizon_steps: 20                    # 5 of 20 ms, then 15 sharing the rest
      fine_steps: 5
      weight:                              # on the perceived error, and the pull home
        specific_force: [1.46, 1.46, 1.0]  # per m/s^2
        angular_velocity: [9.9, 9.9, 9.9]      # per rad/s
        position: [0.6, 0.6, 1.0, 1.0, 1.0, 1.0]   # per m, rad
        velocity: [0.186, 0.186, 1.0, 1.0, 1.0, 1.0]   # per m/s, rad/s
        acceleration: [0.139, 0.139, 0.05, 0.05, 0.05, 0.05]
        jerk: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
      terminal_weight: 1.94                # cost-to-go of where the horizon ends
      # above: the classical filter's motion (road noise); per axis x, y, z, roll, pitch, yaw
      split_hz: [1.2, 1.2, 0.062, 0.0373, 0.0373, 0.0848]
      prediction_cutoff_hz: 0.323          # held: the motion below 0.323 Hz ...
      prediction_decay_s: 0.287            # ... fading over 0.29 s
      prediction_persistence_s: 4.01       # what kept its sign this long is held, unfaded
      prediction_persistence_share: 0.478  # ... this share of it (0 s: off)
      # per axis x, y, z, roll, pitch, yaw: the fade lengthens by this many s per s the
      # motion has kept its sign without easing beyond the onset (launches and braking last;
      # a lane change's sway reverses within 2.5 s, a curve's does not)
      prediction_age_gain: [0.5, 1.0, 0.0, 0.0, 0.0, 0.0]
      prediction_age_onset_s: [0.0, 2.5, 0.0, 0.0, 0.0, 0.0]
      budget_s: 0.005                      # a live solve past 5 ms falls back (diagnostics)
      length_margin_m: 0.005
      rate_margin: 0.3                     # reserve for the classical part above the split
      max_iter: 4000                       # rare hard solves converge (live: the budget caps them)
      head_position_m: [0.0, 0.0, 0.85]    # the head it perceives at: the driver's (below)

    # The Stewart platform: PlatformGeometry.from_radii (semi-regular hexagon, leg_1..leg_6
    # counter-clockwise from -x/2 spacing; see washout_ros/core/platform.py). A mid-size
    # six-actuator simulator: 0.45 m stroke, neutral at mid-stroke (1.325 m), 0.5 m/s.
    platform:
      base_radius_m: 1.0
      base_joint_spacing_rad: 0.3490658503988659      # 20 deg
      platform_radius_m: 0.7
      platform_joint_spacing_rad: 0.3490658503988659  # 20 deg
      neutral_height_m: 1.1567572002657125
      min_length_m: 1.1
      max_length_m: 1.55
      max_rate_m_s: 0.5

    # The one setting that ties the cabin to the vehicle: the vehicle point (body frame, metres
    # from the CG) that the upper platform centre stands for. It is the paper's "common washout
    # position". A car: under the driver's seat, 0.3 m below and 0.2 m ahead of the CG.
    cabin:
      platform_centre_m: [0.2, 0.0, -0.3]

    # Occupants: head (vestibular centre) relative to the upper platform centre, platform frame.
    occupants:
      names: [driver]
      driver:
        role: driver
        head_position_m: [0.0, 0.0, 0.85]   # seated head height above the platform centre

    # Optimal washout position (washout_ros/core/fitness.py, eqs. 7-9 and 10-13). Every term
    # is normalised to 1 at the common washout position (cabin.platform_centre_m); see the
    # module docstring for the definitions and the repairs of the paper's loose ends.
    optimizer:
      # search box for r_w: not set, so the cabin (the platform centre and every head, grown
      # by the platform radius; FitnessSettings.box). search_lower_m / search_upper_m
      # ([x, y, z], metres from the CG) set one.
      weight_usage: 1.0                    # actuator usage (time mean of sum |l_i - l_0|)
      weight_correlation: 1.0              # 2 - r: the tangent of the paper's 1 / r at r = 1
      weight_mse: 1.0                      # MSE of perceived specific force (eq. 6)
      angular_weight: 0.0                  # (m/s^2)^2 per (rad/s)^2 of angular-velocity MSE
      flat_tolerance: 0.001                # a coordinate moving F by less (share of F at the
                                           # common position) is held at the common position
      sensitivity_step: 0.05               # probe step, share of the box width
      penalty_actuator: 0.01               # m: inverse barrier on commanded lengths (eqs. 7-8)
      penalty_sensation: 0.01              # n: inverse barrier on eq. 11 (multi-occupant)
      penalty_infeasible: 1000000.0        # scale of the value outside any constraint
      q_master: 0.85                       # eq. 10: f_p <= f_p,common / q
      q_other: 0.75
      mode: single                         # single (eq. 9) or multi (eqs. 10-13)
      task: drive                          # drive, command or fire: names the master
      method: acpso                        # acpso, acpso-paper or pso
      max_evals: 1500
      max_iter: 50
      swarm_size: 30
      seed: 0
      # Co-tuning (washout_ros/core/tuning.py): what the optimizer tunes. Add cueing
      # parameters (tilt.scale, translation.cutoff_rad_s, ...; tilt.scale[1] for one axis) to
      # tune them with the washout position; bounds: optimizer.lower.<name> / upper.<name>
      # (defaults: core/tuning.DEFAULT_BOUNDS). Constraints on every candidate of a co-tuning:
      tune: [washout_position]
      max_tilt_rate_rad_s: 0.06981317      # tilt felt as rotation: 4 deg/s (Groen & Bles 2004)
      max_limited_share: 0.05              # the limits cut at most 5 % of the samples
      max_false_cue_share: 1.0             # per occupant (1: off)
