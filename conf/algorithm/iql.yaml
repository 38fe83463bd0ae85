# @package _global_
# IQL (Kostrikov et al., ICLR 2022) on TorchRL's IQLLoss with the paper's MuJoCo
# hyper-parameters (sources: prdc_torchrl.baseline_pipeline.IQL*Config).
defaults:
  - override /network: iql
  - override /loss: iql_offline
  - override /optim: iql
