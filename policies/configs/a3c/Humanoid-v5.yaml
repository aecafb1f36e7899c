# MuJoCo: Gaussian policy (mean from a tanh MLP, learned log-std), Adam, 20-step rollouts. Same budget keys
# as DDPG/TD3 (total_steps, eval_episodes) so `detctl compare` lines them up.
total_steps: 1000000
n_steps: 20
optimizer: adam
lr: 1.0e-4
entropy_coef: 1.0e-3
value_coef: 0.5
max_grad_norm: 40
head_hidden: 0
hidden: [256, 256]
activation: tanh
init_log_std: -0.5
eval_every: 50000
eval_episodes: 10
checkpoint_every: 100000
