# Accommodation after isolation (issue 23; docs/accommodation.md): the paper simulation's two faults
# (robot 3 additive at 20 s, robot 2 stops at 30 s), and the same with a second fault of robot 3 at
# 50 s, after its first has been compensated or it has been excluded; x accommodation x delay x loss,
# 5 seeds, on the lockstep runner. The base graph is the paper's with every arc both ways
# (configs/accommodation.yaml says why). The second-fault runs last 75 s: at 0.1 s delay robot 3's
# second fault is excluded about 9.6 s after its onset, at 59.6 s, and a 60-s run left 0.4 s of the
# 10 s the goal gives the formation to come back (docs/accommodation.md, "the second fault under delay").
#   zenfdi campaign configs/campaigns/accommodation.yaml --out results/accommodation --jobs 2
#   python -m zenfdi.orchestrator.analysis.accommodation_report results/accommodation docs/campaigns/accommodation
name: accommodation
base: ../accommodation.yaml
runner: lockstep
seeds: [0, 1, 2, 3, 4]
variants:
  paper: {}
  second-fault:
    duration: 75.0
    faults:
      - {robot: 3, kind: additive, vector: [0.3, 0.3], start: 20.0}
      - {robot: 2, kind: stop, start: 30.0}
      - {robot: 3, kind: additive, vector: [-0.3, 0.2], start: 50.0}
sweep:
  accommodation.mode: [none, exclude, compensate, both]
  network.default.delay: [0.0, 0.1]
  network.default.loss: [0.0, 0.1]
margins: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]  # the default, as the report was made
