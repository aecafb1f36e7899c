# CartPole: small MLP, fast target sync, one update per step; reaches 500 in ~15-25k steps.
total_steps: 30000
hidden: [64, 64]
head_hidden: 0
buffer_size: 50000
learning_starts: 1000
batch_size: 64
lr: 1.0e-3
adam_eps: 1.0e-8
loss: mse
max_grad_norm: 10
train_every: 1
target_update_every: 250
eps_start: 1.0
eps_end: 0.02
eps_fraction: 0.3
eval_epsilon: 0.0
eval_every: 2000
stop_return: 475          # CartPole-v1 is "solved" at 475
eval_episodes: 10
checkpoint_every: 10000
save_replay: true
tensorboard: false
