# not tuned in the paper: same MuJoCo defaults (PRDC paper, Table (Full hyper-parameters))
name: walker2d-expert-v2
dataset: d4rl:walker2d-expert-v2
alpha: 2.5
beta: 2.0
reward_scale: 1.0
reward_shift: 0.0
critic_lr: 3.0e-4
discount: 0.99
total_steps: 1000000
