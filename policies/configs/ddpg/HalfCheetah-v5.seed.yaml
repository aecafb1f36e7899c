# Seed report, Tables 2, 5, 6 + Figure 4: best HalfCheetah was delayed DDPG + target smoothing (noise 0.01)
# with critic weight decay w=0.005 (w=0.001 / 0.0002 diverge in the report).
batch_size: 64
buffer_size: 100000
target_sync: hard
hard_sync_every: 50
critic_weight_decay: 0.005
target_smoothing: true
smoothing_noise: 0.01
smoothing_clip: 0.5
policy_delay: 2
noise_start: 0.4
noise_end: 0.1
noise_anneal_steps: 1000000
