# not tuned in the paper: documented defaults (TD3+BC / PRDC MuJoCo defaults)
name: maze2d-umaze-v1
dataset: d4rl:maze2d-umaze-v1
alpha: 2.5
beta: 2.0
reward_scale: 1.0
reward_shift: 0.0
critic_lr: 3.0e-4
discount: 0.99
total_steps: 1000000
