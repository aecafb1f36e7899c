"""policy_node's parameters: the one table the node declares, reads and documents (detctl_ros.params)."""
from detctl_ros.params import Param, ParamTable
from detctl_ros.safety import SOFT_START, STOP_BEHAVIOURS
from detctl_ros.spin import EXECUTORS

NON_NEGATIVE = (0, None)

POLICY_NODE_PARAMS = ParamTable('policy_node', [
    Param('checkpoint', '', 'checkpoint directory to serve, or package://<pkg>/<path> (e.g. '
          'package://detctl_ros/actors/Hopper-v5, a shipped actor); changing it hot-reloads; may be empty in explore '
          'mode with follow_topic: the first announced checkpoint is served'),
    Param('autostart', True, 'configure and activate at start'),
    Param('backend', 'torch', "'torch' (fp32, one thread) or 'onnx' (onnxruntime)", choices=('torch', 'onnx')),
    Param('command_joints', [''], "command joint order (default: the checkpoint's actuated joints, as the bridge "
          'expects)'),
    Param('on_bad_input', 'zero', "'zero' effort or 'hold' the last command", choices=('zero', 'hold')),
    Param('watchdog_timeout', 0.5, 's without joint_states before zero effort (0=off)', range=NON_NEGATIVE),
    Param('watchdog_period', 0.05, 's between watchdog checks'),
    Param('max_state_age', 0.0, 's; states older than this vs the node clock are rejected (0=off; use with '
          'use_sim_time)', range=NON_NEGATIVE),
    Param('odom_max_skew', 0.0, 's; 0 pairs odom with joint_states of the same stamp', range=NON_NEGATIVE),
    Param('observation_extras', True, 'serve actors whose observation has elements no joint_states/odom field '
          "carries, read from a simulator's observation_extras topic (false: refuse them, as a real robot has no "
          'such topic)'),
    Param('mode', 'deterministic', "'deterministic' or 'explore' (Gaussian noise)",
          choices=('deterministic', 'explore')),
    Param('explore_sigma', 0.1, 'explore noise std, fraction of half the action range', range=NON_NEGATIVE),
    Param('explore_sigma_end', -1.0, 'sigma after annealing (<0: no annealing)'),
    Param('explore_anneal_steps', 0, 'commands over which sigma anneals linearly', range=NON_NEGATIVE),
    Param('explore_seed', 0, 'seed of the exploration noise'),
    Param('explore_warmup_steps', 0, 'explore: the first N commands are uniform random in the action box (TD3 '
          'warm-up), then actor + noise', range=NON_NEGATIVE),
    Param('follow_topic', '', 'std_msgs/String topic announcing new checkpoints (e.g. /trainer/new_policy); empty = '
          'do not follow'),
    Param('diagnostics_period', 1.0, 's between /diagnostics messages'),
    Param('log_throttle', 1.0, 's between repeated log lines of one rejection reason', range=NON_NEGATIVE),
    Param('env_spec_topic', 'env_spec', 'latched std_msgs/String (JSON) where a sim_bridge announces its command '
          'joint order and gears; checked against the checkpoint ("" = off)'),
    Param('lockstep_resend', 0.5, 's; a state republished with a stamp answered at least this long ago means the '
          'bridge never got the answer: send the same command again, naming the stamp it answers (0 = never)',
          read_only=True, range=NON_NEGATIVE),
    Param('executor', 'waitset', "'waitset' (states served straight off their wait set), 'single', 'events' or "
          "'multi' (rclpy executors)", choices=EXECUTORS),
    # safety supervisor (detctl_ros/safety.py) and control-rate matching; read at configure
    Param('effort_limits', [0.0], 'N·m / N per command joint (one value: every joint): efforts are clamped to '
          "+-this within the actor's effort range; 0 = the action spec's range alone"),
    Param('slew_rate', [0.0], 'N·m/s per command joint (one value: every joint): the most an effort may change per '
          'second of state time; 0 = off'),
    Param('soft_start', 'realtime', "ramp efforts from zero over ramp_s after activate: 'realtime' (not towards a "
          "bridge announcing lockstep, whose episodes stay exactly detctl eval's), 'always', 'never'",
          choices=SOFT_START),
    Param('ramp_s', 0.5, 's of state time the soft start takes', range=NON_NEGATIVE),
    Param('stop_behaviour', 'zero', "on deactivate, e-stop, joint guard, shutdown and bad input: 'zero' effort, or "
          "'damping' (-damping_kd * joint velocity for damping_s, then zero)", choices=STOP_BEHAVIOURS),
    Param('damping_kd', [1.0], 'N·m·s/rad (N·s/m) per command joint (one value: every joint) for stop_behaviour '
          'damping'),
    Param('damping_s', 1.0, 's the damping stop lasts before zero effort', range=NON_NEGATIVE),
    Param('guard_margin', 0.5, 'rad / m: a joint this far beyond its range stops the robot (stop_behaviour, then '
          'inactive); < 0 = no joint guard'),
    Param('guard_joints', [''], "joints whose range guard_lower/guard_upper give (default: the manifest's "
          'joint_limits, else none, or with guard_from_env those of the env the actor was trained on)'),
    Param('guard_lower', [0.0], 'lower range of each of guard_joints (rad / m)'),
    Param('guard_upper', [0.0], 'upper range of each of guard_joints (rad / m)'),
    Param('guard_from_env', False, 'guard the limited joints of the env the actor was trained on when neither '
          "guard_joints nor the manifest give ranges (off: some envs reset outside them, Ant-v5's ankles by "
          '0.52 rad)'),
    Param('control_period', 0.0, "s: the actor's control period; realtime states faster than it are decimated to "
          "it, slower ones flagged on /diagnostics; 0 = the manifest's, else its env's dt; < 0 = no rate matching"),
])
