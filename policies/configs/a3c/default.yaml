# A3C (Mnih et al. 2016) on Atari: n-step 5, shared RMSProp, entropy 0.01, A3C-paper conv net (16-32 filters, FC 256).
seed: 0
total_steps: 10000000        # env (agent) steps summed over workers
workers: 2                   # these machines have 2 cores; the paper used 16
mp_start: fork               # fork | spawn (torch.multiprocessing start method)
n_steps: 5                   # t_max: steps per rollout before an update
gamma: 0.99
value_coef: 0.5
entropy_coef: 0.01
max_grad_norm: 40
optimizer: rmsprop           # rmsprop | adam, statistics shared across workers
lr: 7.0e-4
rmsprop_alpha: 0.99
rmsprop_eps: 0.1
adam_eps: 1.0e-8
init_log_std: -0.5           # Gaussian policies only
obs_type: pixels             # Atari only: pixels | ram
cnn_channels: [16, 32]
cnn_kernels: [8, 4]
cnn_strides: [4, 2]
head_hidden: 256
hidden: [256, 256]           # MLP body (RAM / vector observations)
activation: relu
# Atari preprocessing (same wrappers as the DQN family)
noop_max: 30
frame_skip: 4
screen_size: 84
frame_stack: 4
terminal_on_life_loss: true
clip_rewards: true
fire_reset: auto
eval_max_steps: 10000
eval_every: 0                # main-process evaluation every N global steps (0: only at the end)
eval_episodes: 5
stop_return: null
checkpoint_every: 500000
threads: 1
tensorboard: true
env_kwargs: {}
log_every: 100              # worker 0 sends loss scalars every N shared updates
