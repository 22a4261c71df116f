# The emulator subset of configs/campaigns/accommodation.yaml (its report: docs/campaigns/accommodation/emulator/):
# the paper's two faults x {none, exclude, both} x delay {0, 0.1 s} x loss {0, 10 %},
# seed 0, 12 real-time runs of 60 s. Each run writes accommodation.json and .npz as the lockstep runner's
# do (the agents report their exclusions and compensations in their final statistics; the same scorer,
# orchestrator/analysis/accommodation.py), so the same report generator reads the campaign:
#   zenfdi campaign configs/campaigns/accommodation-emulator.yaml --out results/accommodation-emulator --jobs 1
#   python -m zenfdi.orchestrator.analysis.accommodation_report results/accommodation-emulator \
#       docs/campaigns/accommodation/emulator
name: accommodation-emulator
base: ../accommodation.yaml
runner: emulator
seeds: [0]
sweep:
  accommodation.mode: [none, exclude, both]
  network.default.delay: [0.0, 0.1]
  network.default.loss: [0.0, 0.1]
margins: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]  # the default, as the report was made
