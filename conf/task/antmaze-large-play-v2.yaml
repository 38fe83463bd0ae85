# PRDC paper, Table (Full hyper-parameters)
name: antmaze-large-play-v2
dataset: d4rl:antmaze-large-play-v2
alpha: 20.0
beta: 15.0
reward_scale: 10000.0
reward_shift: -1.0
critic_lr: 1.0e-3
discount: 0.995
total_steps: 1000000
