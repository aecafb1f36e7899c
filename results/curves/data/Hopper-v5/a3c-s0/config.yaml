activation: tanh
adam_eps: 1.0e-08
algo: a3c
checkpoint_every: 20000
clip_rewards: true
cnn_channels:
- 16
- 32
cnn_kernels:
- 8
- 4
cnn_strides:
- 4
- 2
command: /work/main/.venv/bin/detctl train --algo a3c --seed 0 --run-dir runs/results/Hopper-v5/a3c-s0
  --no-progress --set checkpoint_every=10000 --set total_steps=300000 --set eval_every=10000
  --set checkpoint_every=20000 --set tensorboard=false --env Hopper-v5
entropy_coef: 0.001
env_id: Hopper-v5
env_kwargs: {}
eval_episodes: 10
eval_every: 10000
eval_max_steps: 10000
fire_reset: auto
frame_skip: 4
frame_stack: 4
gamma: 0.99
head_hidden: 0
hidden:
- 256
- 256
init_log_std: -0.5
log_every: 100
lr: 0.0001
max_grad_norm: 40
mp_start: fork
n_steps: 20
noop_max: 30
obs_type: pixels
optimizer: adam
progress: false
resume: null
rmsprop_alpha: 0.99
rmsprop_eps: 0.1
run_dir: runs/results/Hopper-v5/a3c-s0
screen_size: 84
seed: 0
stop_return: null
tensorboard: false
terminal_on_life_loss: true
threads: 1
total_steps: 300000
value_coef: 0.5
workers: 2
