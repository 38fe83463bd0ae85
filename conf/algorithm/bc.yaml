# @package _global_
# Behaviour cloning, the PRDC paper's BC baseline: MSE regression of the dataset actions
# with the TD3+BC actor (sources of the defaults: prdc_torchrl.baseline_pipeline.BC*Config).
defaults:
  - override /network: bc
  - override /loss: bc
  - override /optim: bc
