# PRDC paper, Table (Full hyper-parameters)
name: antmaze-medium-play-v2
dataset: d4rl:antmaze-medium-play-v2
alpha: 7.5
beta: 7.5
reward_scale: 10000.0
reward_shift: -1.0
critic_lr: 1.0e-3
discount: 0.995
total_steps: 1000000
