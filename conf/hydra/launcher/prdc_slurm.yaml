# A Slurm preset (pip install -e ".[slurm]"): one GPU and 4 CPUs per run, 12 hours.
# prdc-train -m hydra/launcher=prdc_slurm hydra.launcher.partition=<yours> task=... seed=0,1,2,3,4
defaults:
  - submitit_slurm

timeout_min: 720
cpus_per_task: 4
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
