# A 3 x 3 smoke test: the SMC of smc_step with the plant's cable length and
# payload mass mismatched (the controller keeps its nominal l = 1 m,
# m = 0.4 kg), 5 s simulated.
#
#   quadload sweep ssp/sweeps/small.yaml --workers 2
name: small
controllers:
  smc: smc_step
grid:
  l: [0.5, 1.0, 2.0]
  m: {start: 0.2, stop: 0.6, num: 3}
targets:
  l: [plant.l]
  m: [plant.m]
metrics: [settling_time_x, max_abs_alpha, overshoot_x_percent, min_cable_tension, steady_state_error_z]
stop_time: 5
output: out/sweeps/small.parquet
