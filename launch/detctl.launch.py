"""Jazzy launch file: sim_bridge + policy_node (+ optional trainer_node) with parameters.

    ros2 launch detctl_ros detctl.launch.py env:=Hopper-v5 checkpoint:=/path/to/actor
    ros2 launch detctl_ros detctl.launch.py env:=InvertedPendulum-v5 mode:=realtime namespace:=env0
    ros2 launch detctl_ros detctl.launch.py env:=InvertedPendulum-v5 trainer:=true explore:=true warmup:=1000 \
        run_dir:=runs/online

The composed layout (bridge + policy in one process) is the `sim_policy` executable; start it directly with a
params file (both of its nodes declare `mode`, which a launch Node's parameters would give to both).

(ros2 launch is not installable from PyPI wheels; with the venv, start the executables directly or use
`make demo`.)
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

ARGS = {
    'env': ('Hopper-v5', 'Gymnasium MuJoCo env id for the bridge (and the trainer)'),
    'env_kwargs': ('{}', 'JSON object of gym.make keyword arguments for the bridge (and the trainer), as the '
                         "actor was trained: its manifest's env_kwargs"),
    'checkpoint': ('', 'actor checkpoint directory served by policy_node'),
    'mode': ('lockstep', 'bridge stepping mode: lockstep | realtime'),
    'seed': ('0', 'bridge seed (episode i is reseeded from it)'),
    'namespace': ('', 'namespace for all nodes (e.g. env0)'),
    'use_sim_time': ('true', 'nodes follow the bridge /clock'),
    'explore': ('false', 'policy_node in explore mode (Gaussian noise) for data collection'),
    'warmup': ('0', 'explore mode: commands that are uniform random before actor + noise'),
    'trainer': ('false', 'also start trainer_node learning from the bridge transitions; the policy follows its '
                         'announced checkpoints (checkpoint may then stay empty in explore mode)'),
    'algo': ('td3', "trainer: 'td3' or 'ddpg'"),
    'run_dir': ('', 'trainer output folder (empty: runs/<env>/trainer-<algo>-s0)'),
}


def generate_launch_description():
    cfg = {k: LaunchConfiguration(k) for k in ARGS}
    # a JSON object handed over as the string parameter the nodes declare (not read as YAML into a dict)
    env_kwargs = ParameterValue(cfg['env_kwargs'], value_type=str)
    sim_time = PythonExpression(["'", cfg['use_sim_time'], "' == 'true'"])
    nodes = [
        Node(package='detctl_ros', executable='sim_bridge', name='sim_bridge', namespace=cfg['namespace'],
             parameters=[{'env': cfg['env'], 'env_kwargs': env_kwargs, 'mode': cfg['mode'], 'seed': cfg['seed'],
                          # with the trainer: no state before it can receive, so it has every transition
                          'wait_for_consumers': PythonExpression(["1 if '", cfg['trainer'], "' == 'true' else 0"])}],
             output='screen'),
        Node(package='detctl_ros', executable='policy_node', name='policy_node', namespace=cfg['namespace'],
             parameters=[{'checkpoint': cfg['checkpoint'], 'use_sim_time': sim_time,
                          'mode': PythonExpression(["'explore' if '", cfg['explore'],
                                                    "' == 'true' else 'deterministic'"]),
                          'explore_warmup_steps': PythonExpression(['int(', cfg['warmup'], ')']),
                          'follow_topic': PythonExpression(["'trainer/new_policy' if '", cfg['trainer'],
                                                            "' == 'true' else ''"])}],
             output='screen'),
        # named `trainer` as when run alone, so its topics are the ones docs/topics.md gives (trainer/new_policy)
        Node(package='detctl_ros', executable='trainer_node', name='trainer', namespace=cfg['namespace'],
             parameters=[{'env': cfg['env'], 'env_kwargs': env_kwargs, 'algo': cfg['algo'], 'run_dir': cfg['run_dir'],
                          'use_sim_time': sim_time}], condition=IfCondition(cfg['trainer']), output='screen'),
    ]
    return LaunchDescription([DeclareLaunchArgument(k, default_value=v, description=d)
                              for k, (v, d) in ARGS.items()] + nodes)
