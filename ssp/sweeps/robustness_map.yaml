# Robustness map: SMC vs PFLC vs ZVDD over the plant's cable length and payload
# mass, every controller designed for the same nominal payload (l = 1 m,
# m = 0.4 kg, the paper's Table 3 case) and kept there: only the plant is
# perturbed (model mismatch), as in the paper's section 4.3 but over the whole
# range l in [0.25, 4] m, m in [0.1, 1] kg.
#
#   quadload sweep ssp/sweeps/robustness_map.yaml --report
#
# 7 x 7 points per controller, 25 s simulated each (147 co-simulations; about
# 8 minutes on 2 cores).
name: robustness_map
controllers:
  smc:                                  # HorizontalSMC, k_lambda = 1
    scenario: smc_step
    set: {horizontal.l: 1.0, horizontal.m: 0.4, horizontal.k_lambda: 1.0,
          altitude.l: 1.0, altitude.m: 0.4}
  pflc:                                 # HorizontalPFLC, paper gains
    scenario: pflc_step
    set: {altitude.l: 1.0, altitude.m: 0.4}
  zvdd:                                 # ZVDD shaper on x_ref + horizontal PD
    scenario: zvdd_step
    set: {horizontal.l: 1.0, horizontal.m: 0.4, altitude.l: 1.0, altitude.m: 0.4,
          shaper.omega: 3.132091952673165}   # sqrt(9.81 / 1), zeta 0.273
grid:
  l: {start: 0.25, stop: 4.0, num: 7, scale: log}
  m: {start: 0.1, stop: 1.0, num: 7}
targets:                                # the plant only: the controllers keep l = 1, m = 0.4
  l: [plant.l]
  m: [plant.m]
stop_time: 25
step: 0.001
output: out/sweeps/robustness_map.parquet
report:
  heatmap: {x: l, y: m, metrics: [settling_time_x, max_abs_alpha, residual_alpha_last],
            mark: {l: 1.0, m: 0.4}}         # the nominal design
