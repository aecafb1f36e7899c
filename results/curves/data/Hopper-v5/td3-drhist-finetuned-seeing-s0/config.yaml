action_history: 2
actor_lr: 0.001
algo: td3
batch_size: 100
buffer_size: 1000000
checkpoint_every: 10000
command: '/work/main/.venv/bin/detctl train --algo td3 --seed 0 --run-dir /root/detctl-runs/Hopper-v5/td3-drhist-finetuned-seeing-s0
  --no-progress --set checkpoint_every=10000 --config paper --set threads=1 --set
  total_steps=300000 --set init_from=/root/detctl-runs/Hopper-v5/td3-friction1.3-s0/stopped-330244
  --set randomize={action_delay: [0, 2], friction_scale: [1.0, 1.5], mass_scale: [0.75,
  1.2]} --set action_history=2 --set observation_history=1 --env Hopper-v5'
critic_lr: 0.001
critic_weight_decay: 0.0
env_id: Hopper-v5
env_kwargs: {}
eval_episodes: 10
eval_every: 5000
fast_path: auto
gamma: 0.99
gradient_steps: 1
hard_sync_every: 50
hidden:
- 400
- 300
init_from: /root/detctl-runs/Hopper-v5/td3-friction1.3-s0/stopped-330244
keep_best: true
learning_starts: 1000
log_every: 1000
noise_anneal_steps: 0
noise_end: 0.1
noise_start: 0.1
observation_history: 1
pause_at: 0
policy_delay: 2
progress: false
randomize:
  action_delay:
  - 0
  - 2
  friction_scale:
  - 1.0
  - 1.5
  mass_scale:
  - 0.75
  - 1.2
resume: null
run_dir: /root/detctl-runs/Hopper-v5/td3-drhist-finetuned-seeing-s0
save_replay: true
seed: 0
smoothing_clip: 0.5
smoothing_noise: 0.2
target_smoothing: true
target_sync: soft
tau: 0.005
tensorboard: true
threads: 1
total_steps: 300000
train_every: 1
twin_critics: true
