# TD3 (Fujimoto et al. 2018): DDPG + twin critics + target smoothing + delayed policy, soft tau. Its settings are
# the defaults of DDPGConfig in policies/ddpg.py, each with its type and one line of doc; keys set here, in an
# <env>.yaml or a profile override them.
{}
