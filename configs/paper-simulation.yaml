# Sec. IV of Arrichiello, Marino, Pierri (TCST 2015): 5 single integrators, two faults.
# The paper's Fig. 1 (the graph) is not in the text. This directed graph is a ring 1->2->3->4->5->1
# plus the arc 4->2: strongly connected, and robots 4 and 5 exchange nothing directly with robot 3,
# robot 5 nothing with robot 2, so detecting faults of 2 and 3 needs the observer's multi-hop estimate.
name: paper-simulation
seed: 0
duration: 60.0
robots:
  count: 5
  placement: {kind: uniform_box, center: [1.5, 2.0], size: [2.0, 2.0]}
graph:
  kind: arcs
  arcs: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [4, 2]]
plant:
  model: single_integrator
  rate: 200.0
  measurement_noise: 0.05
  model_uncertainty: 0.05
agents:
  rate: 50.0
  k_o: 2.0
  k_c: 1.3
task:
  # the paper gives no numbers for its sinusoid: the centroid advances 0.05 m/s along x while
  # oscillating 0.5 m in y with a 40 s period
  centroid: {kind: sinusoid, center: [1.5, 2.0], velocity: [0.05, 0.0], amplitude: [0.0, 0.5], omega: 0.157}
  formation:
    - {kind: line, t: 0.0, spacing: 0.4, direction: [0.0, 1.0]}
faults:
  - {robot: 3, kind: additive, vector: [0.3, 0.3], start: 20.0}
  - {robot: 2, kind: stop, start: 30.0}
thresholds:
  mode: exact
  clear_hold: 1.0
