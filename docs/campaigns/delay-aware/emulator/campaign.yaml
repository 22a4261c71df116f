name: delay-aware-emulator
base: ../paper-simulation.yaml
runner: emulator
seeds:
- 0
- 1
sweep:
  network.default.delay:
  - 0.0
  - 0.1
  network.default.loss:
  - 0.0
  - 0.3
variants:
  exact-instant:
    thresholds.mode: exact
    thresholds.max_age: 'off'
  exact-age:
    thresholds.mode: exact
    thresholds.max_age: auto
    agents.reception: newest
  exact-fixed-lag:
    thresholds.mode: exact
    thresholds.max_age: auto
    agents.reception: fixed_lag
  calibrated:
    thresholds.mode: calibrated
set:
  thresholds.calibration: paper-simulation.calibration.json
margins:
- 0.5
- 0.75
- 1.0
- 1.25
- 1.5
- 2.0
zenfdi: 0.1.0
