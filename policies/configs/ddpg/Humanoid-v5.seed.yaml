# Seed report, Table 5/6: "Delayed DDPG + smoothing (target noise 0.01)" on Humanoid (3614.43).
batch_size: 64
buffer_size: 100000
target_sync: hard
hard_sync_every: 50
target_smoothing: true
smoothing_noise: 0.01
smoothing_clip: 0.5
policy_delay: 2
noise_start: 0.4
noise_end: 0.1
noise_anneal_steps: 2000000
total_steps: 2000000
