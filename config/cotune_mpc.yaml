# Co-tuning the model predictive cueing: a parameter file to add after washout.yaml (or
# spaag.yaml) and cotune.yaml (optimizer --params-file config/washout.yaml --params-file
# config/cotune.yaml --params-file config/cotune_mpc.yaml ...). The fitness and constraints
# are cotune.yaml's but for the two changes below; the method is the MPC, and what is tuned
# its washout position with the MPC parameters that trade a manoeuvre that lasts against one
# that reverses (the held prediction's decay, the pull home in surge and sway, the terminal
# cost; README, "Model predictive cueing"). Every candidate runs the whole chain (one
# simulate() per candidate and bag, seconds each): spread it with --workers or --scheduler.
# The result carries the mpc.* values: run washout_filter with method mpc to use them.
/**:
  ros__parameters:
    method: mpc
    optimizer:
      # No actuator barrier (eqs. 7-8): the MPC keeps the lengths inside their limits by its
      # own constraints and uses the stroke up to them, where the barrier charged it 3-4 on
      # the launches and curves (against 1.5 for what is felt). With it the worst bag of the
      # fitness was the one nearest the limits, not the one felt worst, and the tuning traded
      # the rough motorway's cues for stroke (bench/corpus_tuning.py --method mpc: held-out
      # worst 0.42 of standing still at the shipped MPC, 1.16 tuned). Outside the limits is
      # still infeasible, and max_limited_share still holds.
      penalty_actuator: 0.0
      # the specific force (the target measure); the angular velocity is reported
      angular_weight: 0.0
      # 4.08 deg/s: the MPC keeps its tilt within 4 deg/s by its own constraint, at its
      # control steps on its prediction; measured at every sample of the signal it reads up
      # to 1 % above (4.03 on the rough slalom, README "Limits and tilt"), and at 4.0 exactly
      # every candidate there was infeasible, the search led by the penalty's gradient
      max_tilt_rate_rad_s: 0.0712
      tune: [washout_position, mpc.prediction_decay_s, 'mpc.weight.position[0]',
             'mpc.weight.position[1]', mpc.terminal_weight]
      lower:
        mpc:
          prediction_decay_s: 0.1
          weight:
            position: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
          terminal_weight: 0.3
      upper:
        mpc:
          prediction_decay_s: 3.0
          weight:
            position: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
          terminal_weight: 3.0
      swarm_size: 10
      max_evals: 40
