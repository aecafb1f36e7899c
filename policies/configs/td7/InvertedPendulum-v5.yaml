# A quick TD7 on the small pendulum for the learning tests: narrow networks, a short warm-up.
total_steps: 15000
learning_starts: 1000
zs_dim: 64
enc_hidden: 64
actor_hidden: 64
critic_hidden: 64
batch_size: 128
encoder_lr: 1.0e-3
actor_lr: 1.0e-3
critic_lr: 1.0e-3
eval_every: 2500
eval_episodes: 5
checkpoint_every: 5000
