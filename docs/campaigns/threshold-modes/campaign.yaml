name: threshold-modes
base: ../paper-simulation.yaml
runner: lockstep
seeds:
- 0
- 1
- 2
- 3
- 4
sweep:
  thresholds.mode:
  - paper
  - exact
  - calibrated
  network.default.delay:
  - 0.0
  - 0.05
  - 0.2
  network.default.loss:
  - 0.0
  - 0.3
variants: {}
set:
  thresholds.calibration: paper-simulation.calibration.json
margins:
- 0.5
- 0.75
- 1.0
- 1.5
- 2.0
zenfdi: 0.1.0
