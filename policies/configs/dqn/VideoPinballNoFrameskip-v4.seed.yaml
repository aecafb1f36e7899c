# The seed report's Table 1 for VideoPinball (RAM, MLP 512-256-256): B 32, lr 5e-4 Adam, gamma 0.99, eps 0.6 -> 0.1 over 500 episodes,
# MSE TD loss (Algorithm 1). The report gives D, C, skip frame and episode number only as ranges
# (D 2e4-1e5, C 100-500, skip 16-50, episodes 100-500); the values below are our picks inside them.
# write_prob (the seed's random write-to-buffer) is not quantified in the report: 0.5 assumed.
batch_size: 32
lr: 5.0e-4
adam_eps: 1.0e-8
gamma: 0.99
loss: mse
max_grad_norm: null
eps_schedule: episodes
eps_start: 0.6
eps_end: 0.1
eps_episodes: 500
buffer_size: 20000          # D
target_update_every: 100  # C
train_every: 50          # "skip frame": one update every k env steps
max_episodes: 100         # episode number
learning_starts: 1000
write_prob: 0.5
total_steps: 5000000     # upper bound; max_episodes normally ends the run first
obs_type: ram
hidden: [512, 256, 256]
head_hidden: 0
