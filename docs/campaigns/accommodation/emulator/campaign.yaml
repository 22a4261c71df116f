name: accommodation-emulator
base: ../accommodation.yaml
runner: emulator
seeds:
- 0
sweep:
  accommodation.mode:
  - none
  - exclude
  - both
  network.default.delay:
  - 0.0
  - 0.1
  network.default.loss:
  - 0.0
  - 0.1
variants: {}
set: {}
margins:
- 0.5
- 0.75
- 1.0
- 1.25
- 1.5
- 2.0
zenfdi: 0.1.0
