# DQN family, standard Atari settings (Nature DQN network and preprocessing, RL Baselines3 Zoo hyper-parameters).
# They are the defaults of DQNConfig in policies/dqn.py (and AtariOptions in policies/atari.py), each with its
# type and one line of doc (`detctl config dqn --env PongNoFrameskip-v4` lists them); keys set here, in an
# <env>.yaml or a profile override them. double / dueling come from the algorithm name (policies/registry.py).
{}
