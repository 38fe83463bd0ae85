# A Ray preset (pip install -e ".[ray]"): runs on the Ray cluster at `address`, or
# starts a local one. prdc-train -m hydra/launcher=prdc_ray task=... seed=0,1,2,3,4
defaults:
  - ray

ray:
  init:
    address: null
  remote:
    num_cpus: 2
    num_gpus: 0
