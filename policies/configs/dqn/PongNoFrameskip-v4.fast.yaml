# Pong to +18 on a 2-core CPU's budget (RESULTS.md): spend the compute on updates, not on a big network.
# The Nature CNN's convolutions cost ~60-80 ms per batch-32 update on one core here, which at one update per
# 4 agent steps left our 500k-step runs at -8; the data-efficient Rainbow network (van Hasselt et al. 2019:
# 32x5x5/5 -> 64x5x5/5 -> 256) costs ~20 ms, so this profile updates after every agent step (replay ratio 32,
# as in the common fast Pong DQN recipes) with 3-step returns, Double + Dueling (run it as `dddqn`).
cnn_channels: [32, 64]
cnn_kernels: [5, 5]
cnn_strides: [5, 5]
head_hidden: 256             # each dueling stream's hidden layer
n_step: 3
batch_size: 32
train_every: 1
target_update_every: 2000    # agent steps = updates here (DER: 2000 updates)
buffer_size: 100000
learning_starts: 10000
lr: 1.0e-4
total_steps: 1000000
eps_fraction: 0.1            # epsilon 1 -> 0.01 over the first 100k steps
eps_end: 0.01
eval_every: 50000
eval_episodes: 5
stop_return: 19
checkpoint_every: 25000
tensorboard: false
