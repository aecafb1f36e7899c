# Seed report, Table 2 + Table 4: DDPG on Hopper with hard target sync every C=50 (C=10 collapses).
# Learning rates are "env-dependent" and not given in the report: DDPG-paper values (1e-4 / 1e-3) are used.
batch_size: 64
buffer_size: 100000
target_sync: hard
hard_sync_every: 50
noise_start: 0.4
noise_end: 0.1
noise_anneal_steps: 1000000   # the seed anneals over its 3000-5000 episodes; here over the whole run
train_every: 1
critic_weight_decay: 0.0
