# RL-Zoo-style TD3 on Humanoid: 2M steps, 10k random warm-up, Gymnasium's full observation. Its com-inertia,
# com-velocity and contact-force blocks are on no joint_states/odom field: sim_bridge publishes them on
# observation_extras and policy_node pairs them with each state, so the actor is served over topics by a
# simulator (not by a robot). For a robot-servable actor leave them out (about 2.5x slower to learn here,
# RESULTS.md):  --set 'env_kwargs={include_cinert_in_observation: false, include_cvel_in_observation: false,
#                                  include_cfrc_ext_in_observation: false}'
total_steps: 2000000
learning_starts: 10000
