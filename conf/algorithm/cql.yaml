# @package _global_
# CQL(H)-SAC (Kumar et al., NeurIPS 2020) on TorchRL's CQLLoss with the CQL code's MuJoCo
# settings, from memory (sources: prdc_torchrl.baseline_pipeline.CQL*Config).
defaults:
  - override /network: cql
  - override /loss: cql_offline
  - override /optim: cql
