name: loss-tolerant-emulator
base: ../paper-simulation.yaml
runner: emulator
seeds:
- 0
- 1
sweep:
  network.default:
  - jitter:
      kind: uniform
      scale: 0.48
    loss: 0.0
  - jitter:
      kind: uniform
      scale: 0.48
    loss: 0.3
  - delay: 0.08
    loss: 0.3
variants:
  fixed:
    agents.reception: fixed_lag
    thresholds.lag_window: 0.0
  window:
    agents.reception: fixed_lag
    thresholds.lag_window: auto
  recovery:
    agents.reception: fixed_lag
    thresholds.lag_window: auto
    agents.recovery.enabled: true
    agents.recovery.slack: auto
  fixed-recovery:
    agents.reception: fixed_lag
    thresholds.lag_window: 0.0
    agents.recovery.enabled: true
    agents.recovery.slack: auto
set:
  thresholds.mode: exact
  thresholds.max_age: auto
  thresholds.reentry_margin: 0.05
margins:
- 1.0
zenfdi: 0.1.0
