# The three threshold modes side by side on the paper simulation, under delay and loss, in the
# lockstep runner (deterministic, about 3 minutes):
#   zenfdi campaign configs/campaigns/threshold-modes.yaml --out results/threshold-modes --jobs 2
# The calibration was made by
#   zenfdi calibrate configs/paper-simulation.yaml --runs 5 --margin 1.5 --transient 10 --output configs/paper-simulation.calibration.json
# on the ideal network: under delay and loss it is calibrated for conditions it does not see.
name: threshold-modes
base: ../paper-simulation.yaml
runner: lockstep
seeds: [0, 1, 2, 3, 4]
set:
  thresholds.calibration: paper-simulation.calibration.json
sweep:
  thresholds.mode: [paper, exact, calibrated]
  network.default.delay: [0.0, 0.05, 0.2]
  network.default.loss: [0.0, 0.3]
margins: [0.5, 0.75, 1.0, 1.5, 2.0]
