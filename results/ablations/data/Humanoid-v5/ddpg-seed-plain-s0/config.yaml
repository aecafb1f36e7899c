actor_lr: 0.0001
algo: ddpg
batch_size: 64
buffer_size: 100000
checkpoint_every: 20000
command: /work/main/.venv/bin/detctl train --algo ddpg --seed 0 --run-dir runs/results/Humanoid-v5/ddpg-seed-plain-s0
  --no-progress --set checkpoint_every=10000 --config seed --set policy_delay=1 --set
  target_smoothing=false --set total_steps=300000 --set eval_every=10000 --set checkpoint_every=20000
  --set tensorboard=false --env Humanoid-v5
critic_lr: 0.001
critic_weight_decay: 0.0
env_id: Humanoid-v5
env_kwargs: {}
eval_episodes: 10
eval_every: 10000
fast_path: auto
gamma: 0.99
gradient_steps: 1
hard_sync_every: 50
hidden:
- 400
- 300
keep_best: true
learning_starts: 10000
log_every: 1000
noise_anneal_steps: 2000000
noise_end: 0.1
noise_start: 0.4
pause_at: 0
policy_delay: 1
progress: false
resume: null
run_dir: runs/results/Humanoid-v5/ddpg-seed-plain-s0
save_replay: true
seed: 0
smoothing_clip: 0.5
smoothing_noise: 0.01
target_smoothing: false
target_sync: hard
tau: 0.005
tensorboard: false
threads: 1
total_steps: 300000
train_every: 1
twin_critics: false
