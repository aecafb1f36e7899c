adam_eps: 0.00015
algo: dddqn
amp_bf16: false
batch_size: 32
buffer_size: 100000
checkpoint_every: 25000
clip_rewards: true
cnn_channels:
- 32
- 64
cnn_kernels:
- 5
- 5
cnn_strides:
- 5
- 5
command: /work/main/.venv/bin/detctl train --algo dddqn --seed 1 --run-dir runs/results/PongNoFrameskip-v4/dddqn-fast-s1
  --no-progress --set checkpoint_every=10000 --config fast --set threads=2 --set checkpoint_every=25000
  --env PongNoFrameskip-v4
double: true
dueling: true
env_id: PongNoFrameskip-v4
env_kwargs: {}
eps_end: 0.01
eps_episodes: 500
eps_fraction: 0.1
eps_schedule: steps
eps_start: 1.0
eval_episodes: 5
eval_epsilon: 0.05
eval_every: 50000
eval_max_steps: 10000
fire_reset: auto
frame_skip: 4
frame_stack: 4
gamma: 0.99
gradient_steps: 1
head_hidden: 256
hidden:
- 512
- 256
- 256
learning_starts: 10000
log_every: 100
loss: huber
lr: 0.0001
max_episodes: 0
max_grad_norm: 10
n_step: 3
noop_max: 30
obs_type: pixels
progress: false
resume: null
run_dir: runs/results/PongNoFrameskip-v4/dddqn-fast-s1
save_replay: false
screen_size: 84
seed: 1
stop_return: 19
target_update_every: 2000
tensorboard: false
terminal_on_life_loss: true
threads: 2
total_steps: 1000000
train_every: 1
write_prob: 1.0
