# TD3 (Fujimoto et al. 2018) defaults: DDPG + twin critics + target smoothing + delayed policy, soft tau.
seed: 0
total_steps: 1000000
learning_starts: 25000      # uniform random actions before learning (TD3 paper: 25k for Hopper etc.)
buffer_size: 1000000
batch_size: 256
gamma: 0.99
hidden: [400, 300]
actor_lr: 3.0e-4
critic_lr: 3.0e-4
critic_weight_decay: 0.0
# exploration: Gaussian, sigma as a fraction of the half action range, linearly annealed
noise_start: 0.1
noise_end: 0.1
noise_anneal_steps: 0
# trick flags
target_sync: soft           # soft | hard
tau: 0.005
hard_sync_every: 50         # C, in critic updates (used when target_sync: hard)
twin_critics: true
target_smoothing: true
smoothing_noise: 0.2
smoothing_clip: 0.5
policy_delay: 2
train_every: 1              # the seed's "skip frame": train every k env steps
gradient_steps: 1           # updates each time we train
# bookkeeping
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
# Domain randomisation of the training env only (policies/randomization.py); the evaluation env is never
# randomised. Each key: null (off), a number (fixed) or [lo, hi] drawn per episode from the env's seeded RNG,
# e.g. --set randomize.action_delay=[0,2] --set randomize.friction_scale=[0.7,1.3]. Kept in the manifest's config.
randomize:
  mass_scale: null          # every body's mass and rotational inertia x s
  friction_scale: null      # every geom's friction coefficients x s
  obs_noise: null           # Gaussian sigma per observation element, as a fraction of its running std
  action_delay: null        # the env applies the action from k control steps before (integers; zeros first)
