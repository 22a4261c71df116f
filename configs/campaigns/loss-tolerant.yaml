# A proven threshold that survives jitter, reordering and loss (issue 19): the paper simulation in the
# lockstep runner, 5 seeds, on every link:
#   base lag {0.05, 0.1, 0.5 s} (the derived max_age: one agent period + delay + bounded jitter)
#   x jitter {none: a fixed delay of base lag - 1 period; uniform on [0, base lag - 1 period], no delay}
#   x loss {0, 10 %, 30 % Bernoulli; Gilbert-Elliott bursts: good->bad 0.025, bad->good 0.25 per message,
#           all lost in bad (9.1 % of messages, bursts of 4 on average)}
#   plus reordering at base lag 0.1 s (30 % of Y held back 50 ms, without loss and at 30 %)
#   x reception (the variants):
#     newest    the paper's observer, newest Y (bootstrapped bound; beyond 0.12 s not proven, falls back)
#     fixed     fixed-lag reception, no lag window (thresholds.lag_window: 0)
#     window    fixed-lag reception with the lag window (lag_window: auto: loop gain at most 1/2 where a
#               link loses, jitters or reorders; none where it only delays, so there it is `fixed`)
#     recovery  window + re-requesting lost Y from the sender (agents.recovery, with slack: auto, one
#               retransmission's time added to the base lag)
#     fixed-recovery  fixed-lag reception with recovery and no window: the thresholds of `fixed` (which
#               flag both paper faults at 0.5 s), with recovery to keep lost Y within the base lag
# Every proven variant gets a 5 % re-entry margin: a violation's error term within it keeps or restores
# the guarantee (docs/math.md, "a guarantee that comes back").
#   nice -n 10 zenfdi campaign configs/campaigns/loss-tolerant.yaml --out results/loss-tolerant --jobs 2
#   python -m zenfdi.orchestrator.analysis.guarantee_report results/loss-tolerant docs/campaigns/loss-tolerant
# The recovery and fixed-recovery rows need agents.recovery (the recovery branch); until it is merged,
# run the others with those variants left out (the report marks the missing rows as pending).
name: loss-tolerant
base: ../paper-simulation.yaml
runner: lockstep
seeds: [0, 1, 2, 3, 4]
set:
  thresholds.mode: exact
  thresholds.max_age: auto
  thresholds.reentry_margin: 0.05
variants:
  newest: {agents.reception: newest}
  fixed: {agents.reception: fixed_lag, thresholds.lag_window: 0.0}
  window: {agents.reception: fixed_lag, thresholds.lag_window: auto}
  recovery: {agents.reception: fixed_lag, thresholds.lag_window: auto, agents.recovery.enabled: true, agents.recovery.slack: auto}
  fixed-recovery: {agents.reception: fixed_lag, thresholds.lag_window: 0.0, agents.recovery.enabled: true, agents.recovery.slack: auto}
sweep:
  network.default:
    - {delay: 0.03, loss: 0.0}
    - {delay: 0.03, loss: 0.1}
    - {delay: 0.03, loss: 0.3}
    - {delay: 0.03, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    - {jitter: {kind: uniform, scale: 0.03}, loss: 0.0}
    - {jitter: {kind: uniform, scale: 0.03}, loss: 0.1}
    - {jitter: {kind: uniform, scale: 0.03}, loss: 0.3}
    - {jitter: {kind: uniform, scale: 0.03}, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    - {delay: 0.08, loss: 0.0}
    - {delay: 0.08, loss: 0.1}
    - {delay: 0.08, loss: 0.3}
    - {delay: 0.08, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    - {jitter: {kind: uniform, scale: 0.08}, loss: 0.0}
    - {jitter: {kind: uniform, scale: 0.08}, loss: 0.1}
    - {jitter: {kind: uniform, scale: 0.08}, loss: 0.3}
    - {jitter: {kind: uniform, scale: 0.08}, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    - {delay: 0.48, loss: 0.0}
    - {delay: 0.48, loss: 0.1}
    - {delay: 0.48, loss: 0.3}
    - {delay: 0.48, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    - {jitter: {kind: uniform, scale: 0.48}, loss: 0.0}
    - {jitter: {kind: uniform, scale: 0.48}, loss: 0.1}
    - {jitter: {kind: uniform, scale: 0.48}, loss: 0.3}
    - {jitter: {kind: uniform, scale: 0.48}, burst: {p_good_to_bad: 0.025, p_bad_to_good: 0.25}}
    # reordering: 30 % of Y held back 50 ms more, overtaken by later ones (base lag 0.1 s)
    - {delay: 0.03, reorder: 0.3, reorder_delay: 0.05, loss: 0.0}
    - {delay: 0.03, reorder: 0.3, reorder_delay: 0.05, loss: 0.3}
margins: [1.0]
