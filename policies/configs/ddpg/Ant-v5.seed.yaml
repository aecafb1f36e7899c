# Seed report, Tables 2, 3, 6: plain DDPG on Ant (1468.96). Contact forces are left out of the observation
# so the policy can be served from joint_states + odom alone (see docs/topics.md).
batch_size: 64
buffer_size: 100000
target_sync: hard
hard_sync_every: 50
noise_start: 0.4
noise_end: 0.1
noise_anneal_steps: 1000000
env_kwargs:
  include_cfrc_ext_in_observation: false
