# Sec. V of Arrichiello, Marino, Pierri (TCST 2015): 4 Khepera III unicycles on an undirected ring.
# The centroid travels 20 m along a straight line with a trapezoidal speed profile (peak 0.16 m/s)
# while the formation switches from a line to a circle; robot 4 gets a null input for 80 < t < 110 s.
# Thresholds are calibrated, as the paper's "empirical procedure"; the calibration file shipped next
# to this scenario was made by the command recorded inside it:
#   zenfdi calibrate configs/paper-experiment.yaml --runs 5 --margin 1.5 --transient 10
name: paper-experiment
seed: 0
duration: 160.0
robots:
  count: 4
  placement: {kind: uniform_box, center: [1.0, 1.0], size: [2.0, 2.0]}
  heading: 0.0
graph:
  kind: ring
plant:
  model: unicycle
  offset: 0.05
  rate: 200.0
  measurement_noise: 0.05   # localization error "of the order of 0.05 m"
  model_uncertainty: 0.05
agents:
  rate: 50.0
  k_o: 2.0
  k_c: 1.3
task:
  centroid: {kind: trapezoid, start: [1.5, 1.5], end: [21.5, 1.5], t_start: 5.0, duration: 140.0, ramp: 15.0}
  formation:
    - {kind: line, t: 0.0, spacing: 0.5, direction: [0.0, 1.0]}
    - {kind: circle, t: 50.0, radius: 0.5}
faults:
  - {robot: 4, kind: stop, start: 80.0, end: 110.0}
thresholds:
  mode: calibrated
  calibration: paper-experiment.calibration.json
  clear_hold: 1.0
