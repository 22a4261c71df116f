# The paper simulation (Sec. IV: 5 single integrators, robot 3's additive fault at 20 s, robot 2 stops
# at 30 s) with accommodation (issue 23, docs/accommodation.md). One change to the paper's scenario:
# its graph, a directed ring plus the arc 4 -> 2, survives no exclusion at all (without any one robot
# some robot can no longer reach the others: `zenfdi thresholds` says so), so here the same arcs go
# both ways. Without robot 2, or robots 2 and 3, the remaining robots still form a connected graph.
name: accommodation
seed: 0
duration: 60.0
robots:
  count: 5
  placement: {kind: uniform_box, center: [1.5, 2.0], size: [2.0, 2.0]}
graph:
  kind: arcs
  arcs: [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [4, 2]]
  undirected: true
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
  centroid: {kind: sinusoid, center: [1.5, 2.0], velocity: [0.05, 0.0], amplitude: [0.0, 0.5], omega: 0.157}
  formation:
    - {kind: line, t: 0.0, spacing: 0.4, direction: [0.0, 1.0]}
faults:
  - {robot: 3, kind: additive, vector: [0.3, 0.3], start: 20.0}
  - {robot: 2, kind: stop, start: 30.0}
thresholds:
  mode: exact
  clear_hold: 1.0
accommodation:
  mode: both
  hold: 1.0
  commit_lag: 0.5
  vote_every: 5
  compensation: {bandwidth: 1.0, settle: 6.0, window: 2.0, tolerance: 0.01, limit: 1.0, give_up: 10.0, grace: 15.0}
