# A quick, reliable TD3 on the small pendulum (solves it in ~10k steps, a few minutes on one core).
# Hard target sync (the seed's trick) instead of soft tau: with tau=0.005 the 64-64 critic needs several times
# more steps on this task; twin critics, target smoothing and the delayed actor stay on.
total_steps: 15000
learning_starts: 1000
hidden: [64, 64]
actor_lr: 1.0e-3
critic_lr: 1.0e-3
batch_size: 128
target_sync: hard
hard_sync_every: 50
eval_every: 2500
eval_episodes: 5
checkpoint_every: 5000
