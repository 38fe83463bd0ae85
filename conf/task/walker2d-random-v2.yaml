# PRDC paper, Table (Full hyper-parameters)
name: walker2d-random-v2
dataset: d4rl:walker2d-random-v2
alpha: 2.5
beta: 2.0
reward_scale: 1.0
reward_shift: 0.0
critic_lr: 3.0e-4
discount: 0.99
total_steps: 1000000
