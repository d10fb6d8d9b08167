# Co-tuning for the specific force alone: a parameter file to add after washout.yaml (or
# spaag.yaml) and cotune.yaml (optimizer --params-file config/washout.yaml --params-file
# config/cotune.yaml --params-file config/cotune_specific_force.yaml ...). The fitness is then
# the measure the corpus target is stated in (README, "Over a corpus"): the driver's perceived
# specific-force MSE as a ratio to the platform standing still, worst bag (with --aggregate
# max), and nothing else; the constraints are cotune.yaml's (the tilt rate, the share of
# samples the limits cut, outside the limits infeasible). What it gives up: cotune.yaml's
# angular-velocity term, which charges the tilt coordination's rotation (below the tilt-rate
# threshold, so meant not to be felt) like a perceived error, and its correlation term.
# Measured over the corpus (bench/corpus_tuning.py --params-file this file): held-out worst
# 0.577 of standing still against the default's 0.717 (20 % lower; cotune.yaml's fitness:
# 0.677, 6 %), false cues at most 17.5 % of any bag (the launches 0-0.5 -> 9-17.5 %; fewer
# than the default's on the rough slaloms and motorways), at 2.4 times the default's angular-velocity error on the launches
# (where the vehicle hardly rotates), 4.3 times on the rough motorways, 1.1-1.3 times on the
# slaloms and lane changes and the same on the curves (README, "Over a corpus").
/**:
  ros__parameters:
    optimizer:
      weight_correlation: 0.0
      angular_weight: 0.0
      # no actuator barrier (eqs. 7-8): it charges stroke, not what is felt; leaving the
      # limits stays infeasible and optimizer.max_limited_share still holds
      penalty_actuator: 0.0
      # false cues at most on 22 % of any bag's time: about the shipped default's worst over
      # the corpus (21 %, a rough slalom; none on the launches, lane changes and curves).
      # Without it the tuning bought its ratio with false cues where there were none (31 % of
      # the bundled launch_brake); the compiled kernel counts them, so it costs nothing
      max_false_cue_share: 0.22
      # the classical filter's parameters that decide what is felt, per axis (26 coordinates
      # with the washout position); the damping ratios and soft limits stay as configured
      tune: [washout_position, translation.scale, translation.cutoff_rad_s,
             translation.break_rad_s, tilt.scale, tilt.cutoff_rad_s, tilt.max_angle_rad,
             tilt.max_acceleration_rad_s2, rotation.scale, rotation.cutoff_rad_s]
      max_evals: 4000
