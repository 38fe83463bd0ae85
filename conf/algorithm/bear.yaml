# @package _global_
# BEAR-QL (Kumar et al., NeurIPS 2019) with the official code's defaults, from memory
# (sources and doubts: prdc_torchrl.baseline_pipeline.BEAR*Config).
defaults:
  - override /network: bear
  - override /loss: bear
  - override /optim: bear
