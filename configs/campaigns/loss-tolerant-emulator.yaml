# The emulator subset of configs/campaigns/loss-tolerant.yaml, on a quiet machine: the goal point (base
# lag 0.5 s, uniform jitter up to it) without loss and at 30 %, and base lag 0.1 s at 30 %, for the
# fixed-lag variants, 2 seeds, 24 real-time runs of 60 s. The emulator adds a 10 ms transport allowance
# to the derived age bound (docs/math.md), so base lags are those plus up to one agent period.
#   nice -n 10 zenfdi campaign configs/campaigns/loss-tolerant-emulator.yaml --out results/loss-tolerant-emulator --jobs 1
#   python -m zenfdi.orchestrator.analysis.guarantee_report results/loss-tolerant-emulator \
#       docs/campaigns/loss-tolerant/emulator --campaign configs/campaigns/loss-tolerant-emulator.yaml
name: loss-tolerant-emulator
base: ../paper-simulation.yaml
runner: emulator
seeds: [0, 1]
set:
  thresholds.mode: exact
  thresholds.max_age: auto
  thresholds.reentry_margin: 0.05
variants:
  fixed: {agents.reception: fixed_lag, thresholds.lag_window: 0.0}
  window: {agents.reception: fixed_lag, thresholds.lag_window: auto}
  recovery: {agents.reception: fixed_lag, thresholds.lag_window: auto, agents.recovery.enabled: true, agents.recovery.slack: auto}
  fixed-recovery: {agents.reception: fixed_lag, thresholds.lag_window: 0.0, agents.recovery.enabled: true, agents.recovery.slack: auto}
sweep:
  network.default:
    - {jitter: {kind: uniform, scale: 0.48}, loss: 0.0}
    - {jitter: {kind: uniform, scale: 0.48}, loss: 0.3}
    - {delay: 0.08, loss: 0.3}
margins: [1.0]
