"""sim_policy: sim_bridge and policy_node composed in one process, one thread, still over real topics.

    ros2 run detctl_ros sim_policy --ros-args --params-file sim_policy.yaml
    ros2 run detctl_ros sim_policy --ros-args -p env:=Hopper-v5 -p checkpoint:=results/actors/Hopper-v5

The ROS analogue of a component container: both nodes keep their names, parameters, services, topics and
diagnostics (other processes see and can record `joint_states` and `effort_controller/commands` as usual),
but the lockstep handshake never leaves the process: Fast DDS delivers between the two nodes of one
participant without a transport, and one thread runs bridge step -> policy -> bridge step with no process
wake-up in between. On this machine that is about 2x the steps/s of two processes (benchmarks/
bench_control_loop.py). Use it for fast lockstep evaluation and data collection; keep separate processes
where the policy must run elsewhere (a robot, another machine) or must survive a simulator crash.

Parameters: `-p` values reach both nodes and each takes the ones it declares. Two names are declared by
both: `diagnostics_period` (same meaning) and `mode` (the bridge's lockstep/realtime, the policy's
deterministic/explore), so set `mode` per node in a params file (`sim_bridge:` / `policy_node:` sections).
SIGINT/SIGTERM: the policy publishes zero effort, then both nodes shut down.
"""
import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor

from detctl_ros import policy_node
from detctl_ros.params import ParamError
from detctl_ros.sim_bridge_node import SimBridgeNode, spin_lockstep
from detctl_ros.spin import init_with_stop_flag, spin
from sim_bridge import spec as S


def main(args=None):
    stop = init_with_stop_flag(args)
    import torch
    torch.set_num_threads(1)
    # The policy first, so it is serving before the bridge publishes its first state.
    try:
        policy = policy_node.PolicyNode()
    except ParamError as e:  # a parameter outside its choices or range
        print(f'sim_policy: error: {e}', file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(policy)
    if not policy_node.start(policy):
        return policy_node.abandon(policy)
    try:
        bridge = SimBridgeNode()
    except (S.SpecError, ParamError) as e:
        print(f'sim_policy: error: {e}', file=sys.stderr, flush=True)
        return policy_node.abandon(policy)
    executor.add_node(bridge)
    try:
        if bridge.mode == 'lockstep':
            spin_lockstep(bridge, executor, stop, policy_node.hot_subscriptions(policy))
        else:  # realtime: the bridge's timer paces the loop; the executor serves everything
            spin(policy, executor, 'single', [], stop)
    finally:
        policy_node.finish(policy, stop)
        executor.shutdown()
        bridge.destroy_node()
        policy.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
