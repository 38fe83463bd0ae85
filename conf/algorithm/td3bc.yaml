# @package _global_
# TD3+BC (Fujimoto & Gu, 2021) with TorchRL's TD3BCLoss, on PRDC's networks and
# update order: PRDC without the dataset constraint (its beta -> infinity limit).
defaults:
  - override /loss: td3bc
