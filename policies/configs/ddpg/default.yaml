# DDPG as the seed report (Table 2) runs it: 400-300 nets, hard target sync every C, annealed noise. Only what
# differs from the TD3 defaults (DDPGConfig in policies/ddpg.py) is set here.
learning_starts: 10000
buffer_size: 100000         # seed: D = 1e5
batch_size: 64              # seed: B = 64
actor_lr: 1.0e-4
critic_lr: 1.0e-3
noise_start: 0.4            # seed: sigma 0.35-0.45 -> 0.1-0.15
noise_anneal_steps: 500000
target_sync: hard
# hard_sync_every stays 50 (the default): the seed report sweeps C = 20-200, Hopper best at 50
twin_critics: false
target_smoothing: false
policy_delay: 1
