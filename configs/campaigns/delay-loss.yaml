# How the paper's FDI fares when communication is delayed and lossy: the paper simulation with the
# exact thresholds, fixed delay {0, 50, 200 ms} x Bernoulli loss {0, 10, 30 %} on every link, 5 seeds.
#   zenfdi campaign configs/campaigns/delay-loss.yaml --out results/delay-loss --jobs 3
name: delay-loss
base: ../paper-simulation.yaml
runner: emulator
seeds: [0, 1, 2, 3, 4]
set:
  thresholds.mode: exact
sweep:
  network.default.delay: [0.0, 0.05, 0.2]
  network.default.loss: [0.0, 0.1, 0.3]
margins: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0]
