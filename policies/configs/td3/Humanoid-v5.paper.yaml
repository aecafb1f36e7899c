# Humanoid was not in the TD3 paper; this profile applies the paper's general settings.
hidden: [400, 300]
actor_lr: 1.0e-3
critic_lr: 1.0e-3
batch_size: 100
learning_starts: 10000
