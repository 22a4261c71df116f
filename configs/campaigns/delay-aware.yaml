# Thresholds that account for message age, under delay and loss: the paper simulation in the lockstep
# runner (deterministic), delay {0, 50, 100, 480 ms} x Bernoulli loss {0, 30 %} on every link x 5 seeds,
# four threshold variants:
#   exact-instant    the exact bound of instant communication (thresholds.max_age off)
#   exact-age        the age-aware exact bound of the paper's observer, max_age derived from the delay;
#                    100 ms of delay (max_age 0.12 s) is the largest the small-gain condition admits on
#                    this graph, so at 480 ms it falls back to exact-instant, recorded as not proven
#   exact-fixed-lag  receivers use each neighbour's Y exactly max_age old: the exact bound of a constant lag
#   calibrated       the empirical thresholds of the paper's experiment (calibrated on the ideal network)
#   zenfdi campaign configs/campaigns/delay-aware.yaml --out results/delay-aware --jobs 2
# The emulator subset: configs/campaigns/delay-aware-emulator.yaml.
name: delay-aware
base: ../paper-simulation.yaml
runner: lockstep
seeds: [0, 1, 2, 3, 4]
set:
  thresholds.calibration: paper-simulation.calibration.json
variants:
  exact-instant: {thresholds.mode: exact, thresholds.max_age: "off"}
  exact-age: {thresholds.mode: exact, thresholds.max_age: auto, agents.reception: newest}
  exact-fixed-lag: {thresholds.mode: exact, thresholds.max_age: auto, agents.reception: fixed_lag}
  calibrated: {thresholds.mode: calibrated}
sweep:
  network.default.delay: [0.0, 0.05, 0.1, 0.48]
  network.default.loss: [0.0, 0.3]
margins: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
