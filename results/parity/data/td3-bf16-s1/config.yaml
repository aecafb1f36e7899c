actor_lr: 0.0003
algo: td3
batch_size: 256
buffer_size: 1000000
checkpoint_every: 10000
command: /work/main/detctl_ros/cli.py train --algo td3 --env Hopper-v5 --seed 1 --total-steps
  300000 --run-dir runs/parity/td3-bf16-s1 --no-progress --set eval_every=10000 --set
  eval_episodes=5 --set checkpoint_every=10000 --set tensorboard=false --set threads=1
  --set log_every=2000 --set fast_path=bf16 --set pause_at=40000
critic_lr: 0.0003
critic_weight_decay: 0.0
env_id: Hopper-v5
env_kwargs: {}
eval_episodes: 5
eval_every: 10000
fast_path: bf16
gamma: 0.99
gradient_steps: 1
hard_sync_every: 50
hidden:
- 400
- 300
learning_starts: 25000
log_every: 2000
noise_anneal_steps: 0
noise_end: 0.1
noise_start: 0.1
pause_at: 40000
policy_delay: 2
progress: false
resume: null
run_dir: runs/parity/td3-bf16-s1
save_replay: true
seed: 1
smoothing_clip: 0.5
smoothing_noise: 0.2
target_smoothing: true
target_sync: soft
tau: 0.005
tensorboard: false
threads: 1
total_steps: 300000
train_every: 1
twin_critics: true
