action_history: 2
actor_hidden: 256
actor_lr: 0.0003
algo: td7
batch_size: 256
buffer_size: 1000000
checkpoint_episodes: 10
checkpoint_every: 10000
checkpoint_reset_weight: 0.9
checkpoint_switch_updates: 0
command: '/work/main/.venv/bin/detctl train --algo td7 --seed 0 --run-dir /root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-telling-s0
  --no-progress --set checkpoint_every=10000 --set threads=1 --set total_steps=600000
  --set learning_starts=10000 --set value_clipping=false --set randomize={action_delay:
  [0, 1]} --set action_history=1 --set action_history=2 --set observation_history=1
  --set checkpoint_switch_updates=0 --set checkpoint_episodes=10 --set init_from=/root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-assessed-s0/stopped-240000
  --resume /root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-telling-s0/checkpoints/latest'
critic_hidden: 256
critic_lr: 0.0003
enc_hidden: 256
encoder_lr: 0.0003
env_id: HalfCheetah-v5
env_kwargs: {}
eval_episodes: 10
eval_every: 5000
exploration_noise: 0.1
fast_path: auto
gamma: 0.99
init_from: /root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-assessed-s0/stopped-240000
keep_best: true
lap: true
lap_alpha: 0.4
lap_min_priority: 1.0
learning_starts: 10000
log_every: 1000
observation_history: 1
pause_at: 0
policy_checkpoints: true
policy_delay: 2
progress: false
randomize:
  action_delay:
  - 0
  - 1
resume: /root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-telling-s0/checkpoints/latest
run_dir: /root/detctl-runs/HalfCheetah-v5/td7-dr-finetuned-telling-s0
sale: true
save_replay: true
seed: 0
target_noise: 0.2
target_noise_clip: 0.5
target_update_every: 250
tensorboard: true
threads: 1
total_steps: 600000
value_clipping: false
zs_dim: 256
