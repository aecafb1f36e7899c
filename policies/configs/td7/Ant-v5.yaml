# Contact forces (cfrc_ext) are not observable from joint_states/odom: left out, as for TD3, so the actor is
# served over ROS topics from a robot's own streams.
env_kwargs:
  include_cfrc_ext_in_observation: false
