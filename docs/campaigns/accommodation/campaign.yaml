name: accommodation
base: ../accommodation.yaml
runner: lockstep
seeds:
- 0
- 1
- 2
- 3
- 4
sweep:
  accommodation.mode:
  - none
  - exclude
  - compensate
  - both
  network.default.delay:
  - 0.0
  - 0.1
  network.default.loss:
  - 0.0
  - 0.1
variants:
  paper: {}
  second-fault:
    duration: 75.0
    faults:
    - robot: 3
      kind: additive
      vector:
      - 0.3
      - 0.3
      start: 20.0
    - robot: 2
      kind: stop
      start: 30.0
    - robot: 3
      kind: additive
      vector:
      - -0.3
      - 0.2
      start: 50.0
set: {}
margins:
- 0.5
- 0.75
- 1.0
- 1.25
- 1.5
- 2.0
zenfdi: 0.1.0
