# RL-Zoo-style TD3 on Humanoid: 2M steps, 10k random warm-up. Gymnasium's com-inertia/velocity, actuator-force
# and contact-force blocks are kept (they carry much of the balance information); they are not on joint_states
# or odom, so the manifest marks such an actor ros_observable: false (see docs/topics.md).
total_steps: 2000000
learning_starts: 10000
