# prdc-train's primary config. Groups are structured configs of prdc_torchrl.configs
# (stored in TorchRL's ConfigStore) or files under conf/. `algorithm` comes last: an
# algorithm file overrides the network, loss and optim choices it needs.
defaults:
  - task: lineworld-superhard
  - dataset: offline
  - network: td3
  - loss: prdc
  - optim: td3
  - trainer: prdc_offline
  - logger: csv
  - algorithm: prdc
  - _self_

seed: 0
# Torch intra-op threads; 1 is fastest for these small networks on few cores.
threads: 1
# Continue the run whose checkpoint is in the run directory.
resume: false

hydra:
  run:
    dir: runs/${task.name}/${hydra:runtime.choices.algorithm}/seed_${seed}
  sweep:
    dir: runs/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
