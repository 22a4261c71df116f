name: loss-tolerant
base: ../paper-simulation.yaml
runner: lockstep
seeds:
- 0
- 1
- 2
- 3
- 4
sweep:
  network.default:
  - delay: 0.03
    loss: 0.0
  - delay: 0.03
    loss: 0.1
  - delay: 0.03
    loss: 0.3
  - delay: 0.03
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - jitter:
      kind: uniform
      scale: 0.03
    loss: 0.0
  - jitter:
      kind: uniform
      scale: 0.03
    loss: 0.1
  - jitter:
      kind: uniform
      scale: 0.03
    loss: 0.3
  - jitter:
      kind: uniform
      scale: 0.03
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - delay: 0.08
    loss: 0.0
  - delay: 0.08
    loss: 0.1
  - delay: 0.08
    loss: 0.3
  - delay: 0.08
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - jitter:
      kind: uniform
      scale: 0.08
    loss: 0.0
  - jitter:
      kind: uniform
      scale: 0.08
    loss: 0.1
  - jitter:
      kind: uniform
      scale: 0.08
    loss: 0.3
  - jitter:
      kind: uniform
      scale: 0.08
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - delay: 0.48
    loss: 0.0
  - delay: 0.48
    loss: 0.1
  - delay: 0.48
    loss: 0.3
  - delay: 0.48
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - jitter:
      kind: uniform
      scale: 0.48
    loss: 0.0
  - jitter:
      kind: uniform
      scale: 0.48
    loss: 0.1
  - jitter:
      kind: uniform
      scale: 0.48
    loss: 0.3
  - jitter:
      kind: uniform
      scale: 0.48
    burst:
      p_good_to_bad: 0.025
      p_bad_to_good: 0.25
  - delay: 0.03
    reorder: 0.3
    reorder_delay: 0.05
    loss: 0.0
  - delay: 0.03
    reorder: 0.3
    reorder_delay: 0.05
    loss: 0.3
variants:
  newest:
    agents.reception: newest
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
