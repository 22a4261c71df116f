# The emulator subset of configs/campaigns/accommodation.yaml, for the lead to run when time allows
# (not run yet): the paper's two faults x {none, exclude, both} x delay {0, 0.1 s} x loss {0, 10 %},
# seed 0, 12 real-time runs of 60 s. The emulator writes no accommodation.json yet: the generic report
# scores detection and false alarms; each agent logs its exclusions at level info (--log-level info).
#   zenfdi campaign configs/campaigns/accommodation-emulator.yaml --out results/accommodation-emulator --jobs 1
name: accommodation-emulator
base: ../accommodation.yaml
runner: emulator
seeds: [0]
sweep:
  accommodation.mode: [none, exclude, both]
  network.default.delay: [0.0, 0.1]
  network.default.loss: [0.0, 0.1]
