# Co-tuning for what the occupants feel: a parameter file to add after washout.yaml or
# spaag.yaml (optimizer --params-file config/washout.yaml --params-file config/cotune.yaml ...).
# The paper's fitness (eq. 9) weighs actuator usage like fidelity; tuning the filter with it
# buys less stroke with worse cues (README, "Co-tuning"). Here the usage is not traded: the
# limits are kept by the barrier and by max_limited_share, the tilt by max_tilt_rate_rad_s.
/**:
  ros__parameters:
    optimizer:
      tune: [washout_position, translation.scale, translation.cutoff_rad_s, tilt.scale,
             rotation.scale]
      weight_usage: 0.0
      # the MSE term as the ratio to the platform standing still (not to the default at the
      # common position): over several bags (aggregate max) the worst of what is felt
      mse_reference: still
      weight_correlation: 1.0
      weight_mse: 1.0
      # angular-velocity MSE counted at one perception threshold per (m/s^2)^2 of specific
      # force: (0.17 m/s^2 / 3 deg/s)^2 = 10.7 (m/s^2)^2 per (rad/s)^2 (thresholds of the
      # otoliths and the canals, Reid & Nahon 1985)
      angular_weight: 10.7
      max_evals: 1000
