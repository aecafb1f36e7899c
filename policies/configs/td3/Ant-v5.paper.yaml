# TD3 paper (Fujimoto et al. 2018, Table 3 / Appendix C): 400-300, Adam 1e-3, batch 100, exploration N(0, 0.1),
# policy noise 0.2 clipped at 0.5, delay 2, tau 0.005; purely random actions for the first
# 10000 steps.
hidden: [400, 300]
actor_lr: 1.0e-3
critic_lr: 1.0e-3
batch_size: 100
learning_starts: 10000
env_kwargs:
  include_cfrc_ext_in_observation: false
