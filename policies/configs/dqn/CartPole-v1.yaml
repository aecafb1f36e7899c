# CartPole: 128-128 MLP, one update per step, hard target sync every 500 steps, gamma 0.95 (a shorter
# horizon keeps the Q targets small and the learning stable), evaluate every 1000 steps, stop once "solved".
total_steps: 40000
hidden: [128, 128]
head_hidden: 0
gamma: 0.95
buffer_size: 50000
learning_starts: 1000
batch_size: 64
lr: 1.0e-3
adam_eps: 1.0e-8
loss: huber
max_grad_norm: 10
train_every: 1
gradient_steps: 1
target_update_every: 500
eps_start: 1.0
eps_end: 0.05
eps_fraction: 0.2
eval_epsilon: 0.0
eval_every: 1000
eval_episodes: 10
stop_return: 475          # CartPole-v1 is "solved" at 475
checkpoint_every: 10000
save_replay: true
tensorboard: false
