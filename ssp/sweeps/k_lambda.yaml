# The SMC's pole placement: k_lambda (p_lambda = k_lambda sqrt(g / l)) against
# settling time and swing, for four cable lengths with matched models (plant,
# altitude law and SMC all know l); m = 0.4 kg.
#
#   quadload sweep ssp/sweeps/k_lambda.yaml --report
name: k_lambda
controllers:
  smc: smc_step
grid:
  l: [0.5, 1.0, 2.0, 4.0]
  k_lambda: {start: 0.25, stop: 2.5, num: 9, scale: log}
targets:
  l: [plant.l, altitude.l, horizontal.l]     # matched: the controllers know l
  k_lambda: [horizontal.k_lambda]
metrics: [settling_time_x, max_abs_alpha, overshoot_x_percent, residual_alpha_last, min_cable_tension]
stop_time: 20
output: out/sweeps/k_lambda.parquet
report:
  tradeoff: {variable: k_lambda, x: settling_time_x, y: max_abs_alpha, group: l}
