adam_eps: 0.00015
algo: dddqn
amp_bf16: true
batch_size: 64
buffer_size: 100000
checkpoint_every: 25000
clip_rewards: true
cnn_channels:
- 32
- 64
- 64
cnn_kernels:
- 8
- 4
- 3
cnn_strides:
- 4
- 2
- 1
command: /work/main/.venv/bin/detctl train --algo dddqn --seed 0 --run-dir runs/results/PongNoFrameskip-v4/dddqn-n3-s0
  --no-progress --set checkpoint_every=10000 --set total_steps=500000 --set eps_fraction=0.2
  --set learning_starts=10000 --set n_step=3 --set batch_size=64 --set train_every=4
  --set amp_bf16=true --set threads=2 --set eval_every=50000 --set eval_episodes=5
  --set stop_return=19 --set checkpoint_every=25000 --set tensorboard=false --env
  PongNoFrameskip-v4
double: true
dueling: true
env_id: PongNoFrameskip-v4
env_kwargs: {}
eps_end: 0.01
eps_episodes: 500
eps_fraction: 0.2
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
head_hidden: 512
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
run_dir: runs/results/PongNoFrameskip-v4/dddqn-n3-s0
save_replay: false
screen_size: 84
seed: 0
stop_return: 19
target_update_every: 1000
tensorboard: false
terminal_on_life_loss: true
threads: 2
total_steps: 500000
train_every: 4
write_prob: 1.0
