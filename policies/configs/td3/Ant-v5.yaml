# Contact forces (cfrc_ext) are not observable from joint_states/odom: leave them out so the trained actor
# can be served over ROS topics.
env_kwargs:
  include_cfrc_ext_in_observation: false
