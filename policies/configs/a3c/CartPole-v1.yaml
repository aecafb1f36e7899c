# CartPole: small MLP, Adam, 20-step rollouts.
total_steps: 300000
n_steps: 20
optimizer: adam
lr: 1.0e-3
entropy_coef: 0.01
max_grad_norm: 1.0
head_hidden: 0
hidden: [64, 64]
activation: tanh
eval_every: 10000
eval_episodes: 10
stop_return: 475
checkpoint_every: 50000
tensorboard: false
