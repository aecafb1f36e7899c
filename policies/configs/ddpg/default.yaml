# DDPG as the seed report (Table 2) runs it: 400-300 nets, hard target sync every C, annealed noise.
seed: 0
total_steps: 1000000
learning_starts: 10000
buffer_size: 100000         # seed: D = 1e5
batch_size: 64              # seed: B = 64
gamma: 0.99
hidden: [400, 300]
actor_lr: 1.0e-4
critic_lr: 1.0e-3
critic_weight_decay: 0.0
noise_start: 0.4            # seed: sigma 0.35-0.45 -> 0.1-0.15
noise_end: 0.1
noise_anneal_steps: 500000
target_sync: hard
tau: 0.005
hard_sync_every: 50         # seed: C = 20-200 (Hopper best at 50)
twin_critics: false
target_smoothing: false
smoothing_noise: 0.2
smoothing_clip: 0.5
policy_delay: 1
train_every: 1
gradient_steps: 1
eval_every: 5000
eval_episodes: 10
checkpoint_every: 50000
save_replay: true
keep_best: true             # run_dir/best: actor-only checkpoint of the best evaluation so far
log_every: 1000
threads: 1
# update implementation (policies/fast_update.py): auto | off | bf16 | fp32. auto = bf16 matmuls (fp32 master
# weights, fp32 first/last layers) on AMX CPUs for >=128-unit nets, fp32-fused elsewhere, plain autograd for
# small nets. off = the readable autograd update in policies/ddpg.py. Saved actors are fp32 either way.
fast_path: auto
pause_at: 0                 # >0: stop at the first episode end after this step, resumable (chunked runs)
env_kwargs: {}
tensorboard: true
