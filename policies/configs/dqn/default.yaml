# DQN family, standard Atari settings (Nature DQN network/preprocessing, RL Baselines3 Zoo hyper-parameters).
# double / dueling are set by the algorithm name (dqn, ddqn, dueling, dddqn) in policies/registry.py.
seed: 0
total_steps: 10000000        # agent steps (x4 frames): zoo's 1e7
double: false
dueling: false
obs_type: pixels             # pixels (Nature CNN) | ram (MLP); ignored for non-Atari envs
# network
cnn_channels: [32, 64, 64]   # Nature filter counts (the seed used fewer, counts not given)
cnn_kernels: [8, 4, 3]
cnn_strides: [4, 2, 1]
head_hidden: 512             # the 512-unit FC layer (each dueling stream gets its own)
hidden: [512, 256, 256]      # MLP body for RAM / vector observations (seed: 512-256-256 for RAM)
# replay and learning
buffer_size: 100000          # zoo; Nature used 1e6 (--set buffer_size=1000000: 6.6 GiB with the frame replay)
learning_starts: 100000
batch_size: 32
lr: 1.0e-4
adam_eps: 1.5e-4
gamma: 0.99
n_step: 1                    # n-step returns (Rainbow: 3); frame replay (pixels) only
loss: huber                  # huber | mse
max_grad_norm: 10
train_every: 4               # one update every 4 agent steps
gradient_steps: 1
target_update_every: 1000    # C, in agent steps
write_prob: 1.0              # the seed's "randomly choose whether to write": probability of storing a step
save_replay: false           # store replay.npz in checkpoints for exact resume (large for Atari)
# exploration
eps_schedule: steps          # steps: over eps_fraction * total_steps | episodes: over eps_episodes games
eps_start: 1.0
eps_end: 0.01
eps_fraction: 0.1
eps_episodes: 500
max_episodes: 0              # stop after this many games (0 = no limit; the seed trains 100-500)
# Atari preprocessing (stored in the checkpoint manifest; eval rebuilds it minus training-only parts)
noop_max: 30
frame_skip: 4
screen_size: 84
frame_stack: 4
terminal_on_life_loss: true  # training only
clip_rewards: true           # training only
fire_reset: auto
eval_max_steps: 10000        # the seed caps Atari evaluation at 1e4 steps
# evaluation and bookkeeping
eval_epsilon: 0.05           # Nature evaluates at 0.05 (Rainbow 0.001)
eval_every: 250000
eval_episodes: 5
checkpoint_every: 100000
log_every: 100
threads: 1
amp_bf16: false             # true | auto: bf16 autocast updates (fp32 masters); auto = only with AMX; bench_dqn_pong.py
tensorboard: true
env_kwargs: {}
stop_return: null            # stop when a periodic evaluation's mean reaches this (e.g. "solved" CartPole)
