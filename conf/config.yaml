# prdc-train's primary config. The groups dataset, network, loss, optim, trainer and
# logger are structured configs of prdc_torchrl.config; task, algorithm, tuned and
# hydra/launcher are files under conf/. `algorithm` picks the network, loss and optim
# options of one method; `tuned` then applies that method's values for the task
# (conf/tuned/<algorithm>/<task>.yaml, where its paper or code gives any), and the
# command line wins over both.
defaults:
  - task: lineworld-superhard
  - dataset: offline
  - network: td3
  - loss: prdc
  - optim: td3
  - trainer: offline
  - logger: csv
  - algorithm: prdc
  - _self_
  - optional tuned@_global_: ${algorithm}/${task}
  # The run prints what it does (and logs metrics with its logger): no <job>.log file.
  - override hydra/job_logging: none

seed: 0
# Torch intra-op threads of the run (benchmarks/README.md measures the choice).
threads: 1
# Continue the run whose checkpoint is in the run directory.
resume: false
# Run each gradient step's tensor work under torch.compile (TD3 family: prdc, td3bc,
# td3). Off by default: on the CPU it did not pay (benchmarks/README.md, compile_loop.py).
compile: false
# Measurements added to each evaluation (prdc_torchrl/trainers/probes.py): value (the
# critic's estimate at the start states against their Monte-Carlo return), distance
# (the mean point-to-set distance of the evaluation's state-action pairs, beta 1).
probes: []

hydra:
  # A run's directory names the settings its command line changed (loss.beta=5/), so
  # that another setting gives another directory (prdc_torchrl/config/runs.py).
  run:
    dir: runs/${task.name}/${hydra:runtime.choices.algorithm}/${prdc_variant:${hydra:overrides.task}}seed_${seed}
  sweep:
    dir: runs/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${prdc_sweep_variant:${hydra:overrides.task}}
  # prdc-train writes .hydra/ itself, once a run's settings are checked against the
  # run it would continue: a refused command leaves the record as it was.
  output_subdir: null
  job:
    chdir: false
