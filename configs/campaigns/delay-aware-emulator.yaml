# The delay-aware campaign's subset on the emulator (real processes over Zenoh, in real time):
# delay {0, 100 ms} x loss {0, 30 %} x 2 seeds x the four threshold variants of delay-aware.yaml (32 runs of
# 60 s; on a quiet machine: the report's missed-ticks column says whether it was):
#   zenfdi campaign configs/campaigns/delay-aware-emulator.yaml --out results/delay-aware-emulator --jobs 2
name: delay-aware-emulator
base: ../paper-simulation.yaml
runner: emulator
seeds: [0, 1]
set:
  thresholds.calibration: paper-simulation.calibration.json
variants:
  exact-instant: {thresholds.mode: exact, thresholds.max_age: "off"}
  exact-age: {thresholds.mode: exact, thresholds.max_age: auto, agents.reception: newest}
  exact-fixed-lag: {thresholds.mode: exact, thresholds.max_age: auto, agents.reception: fixed_lag}
  calibrated: {thresholds.mode: calibrated}
sweep:
  network.default.delay: [0.0, 0.1]
  network.default.loss: [0.0, 0.3]
margins: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
