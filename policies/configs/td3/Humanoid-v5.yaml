# RL-Zoo-style TD3 on Humanoid: 2M steps, 10k random warm-up. The observation keeps what a ROS robot
# publishes: qpos/qvel (joint_states + odom) and the actuator forces of the 1-DoF joints (joint_states'
# effort); Gymnasium's com-inertia, com-velocity and contact-force blocks are left out (not on any topic),
# so the trained actor can be served by policy_node over topics (docs/topics.md).
total_steps: 2000000
learning_starts: 10000
env_kwargs:
  include_cinert_in_observation: false
  include_cvel_in_observation: false
  include_cfrc_ext_in_observation: false
