# The small MuJoCo pendulum: Gaussian policy, Adam, 20-step rollouts (the compare demo / test task).
total_steps: 100000
n_steps: 20
optimizer: adam
lr: 3.0e-4
entropy_coef: 1.0e-3
max_grad_norm: 40
head_hidden: 0
hidden: [64, 64]
activation: tanh
init_log_std: -0.5
eval_every: 10000
eval_episodes: 5
checkpoint_every: 50000
