# CartPole (RL Baselines3 Zoo's tuned DQN settings): 256-256 MLP, bursts of 128 updates every 256 steps
# against a target that is frozen during the burst; evaluate every 2000 steps and stop once "solved".
total_steps: 50000
hidden: [256, 256]
head_hidden: 0
buffer_size: 100000
learning_starts: 1000
batch_size: 64
lr: 2.3e-3
adam_eps: 1.0e-8
loss: huber
max_grad_norm: 10
train_every: 256
gradient_steps: 128
target_update_every: 10
eps_start: 1.0
eps_end: 0.04
eps_fraction: 0.16
eval_epsilon: 0.0
eval_every: 2000
eval_episodes: 10
stop_return: 475          # CartPole-v1 is "solved" at 475
checkpoint_every: 10000
save_replay: true
tensorboard: false
