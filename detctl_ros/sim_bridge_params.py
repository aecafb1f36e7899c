"""sim_bridge's parameters: the one table the node declares, reads and documents (detctl_ros.params).

All but the three timeouts are read-only: they shape the simulation and its topics at start."""
from detctl_ros.params import Param, ParamTable

NON_NEGATIVE = (0, None)
SECONDS = (0.0, 3600.0)

SIM_BRIDGE_PARAMS = ParamTable('sim_bridge', [
    Param('env', '', 'Gymnasium MuJoCo env id (e.g. Hopper-v5); exclusive with model', read_only=True),
    Param('model', '', 'path of a plain MJCF model (no reward); exclusive with env', read_only=True),
    Param('env_kwargs', '{}', 'JSON object of keyword arguments for gym.make', read_only=True),
    Param('seed', 0, 'episode k is reset with seed (k=0) or SeedSequence(seed, k)', read_only=True),
    Param('mode', 'lockstep', "'lockstep' (step on each command) or 'realtime' (step on the wall clock)",
          read_only=True, choices=('lockstep', 'realtime')),
    Param('control_period', 0.0, 'seconds per control step; 0 = the env dt. Gymnasium envs always simulate dt per '
          'step (realtime paces to control_period); MJCF models simulate control_period', read_only=True,
          range=NON_NEGATIVE),
    Param('command_timeout', 0.5, 'realtime: seconds without a command before zero effort is applied',
          range=SECONDS),
    Param('lockstep_timeout', 1.0, 'lockstep: seconds without a command before a warning (and on_lockstep_timeout)',
          range=SECONDS),
    Param('on_lockstep_timeout', 'wait', "lockstep timeout: 'wait' (keep waiting) or 'truncate' (end the episode, "
          'reset)', choices=('wait', 'truncate')),
    Param('clock_skew_tolerance', 0.0, 'lockstep: a command whose DDS source timestamp is more than this (s) before '
          'the current state was published is refused as stale (a burst); negative = no check (consumers on other '
          'hosts with unsynchronised clocks)', read_only=True),
    Param('republish_period', 0.1, 'lockstep: republish the waiting state (same stamp) this often, seconds',
          read_only=True),
    Param('auto_reset', True, 'start the next episode when one ends (else wait for the reset service)',
          read_only=True),
    Param('max_episode_steps', 0, 'episode step limit (truncation); 0 = the env default (none for MJCF models)',
          read_only=True, range=NON_NEGATIVE),
    Param('max_effort_factor', 10.0, 'commands beyond this x the effort limit are refused as absurd (smaller ones '
          'clamp)', read_only=True),
    Param('start_paused', False, 'start paused: no state until the resume service is called', read_only=True),
    Param('wait_for_consumers', 0, 'publish the first state only once this many transitions consumers '
          '(trainer_node, detctl record) are matched and acknowledging, so one started first gets every transition '
          'from index 0; 0 = start at once', read_only=True, range=NON_NEGATIVE),
    Param('publish_extras', True, 'publish observation_extras (the observation elements no joint_states/odom field '
          "carries, e.g. Humanoid's com inertia/velocity and contact forces) with each state, so an actor trained on "
          'the full Gymnasium observation can be served; only for envs that have such elements', read_only=True),
    Param('publish_clock', True, 'publish sim time on clock_topic', read_only=True),
    Param('clock_topic', '/clock', "clock topic; use a relative name ('clock') for several bridges in namespaces",
          read_only=True),
    Param('odom_frame', 'odom', 'odom header.frame_id', read_only=True),
    Param('base_frame', 'base_link', 'odom child_frame_id (the twist is expressed in it, REP 105)', read_only=True),
    Param('transitions_depth', 1000, 'keep-last depth of the transitions publisher: how far DDS can repair a lost '
          'sample', read_only=True, range=(1, None)),
    Param('transitions_window', 500, 'lockstep: hold the next step while a consumer acknowledging on '
          'transitions_ack is this many transitions behind (< transitions_depth and no more than a consumer\'s '
          'reader queue, so it loses nothing); 0 = never hold', read_only=True, range=NON_NEGATIVE),
    Param('ack_timeout', 10.0, 'seconds without an acknowledgement after which a consumer no longer holds the '
          'bridge (one that exits stops holding at once)', read_only=True),
    Param('diagnostics_period', 1.0, 'seconds between /diagnostics messages', read_only=True),
    Param('wait_for_commander', True, 'realtime: hold the first state (republished, zero effort, no step) until a '
          'commander has answered it, so a policy that takes seconds to load drives every episode from its first '
          'step (lockstep always waits for answers)', read_only=True),
    Param('commander', '', 'node whose effort commands are applied (a name, or /namespace/name); empty = the first '
          'publisher matched. Commands of any other publisher are refused, counted and logged', read_only=True),
    # declared once the model is loaded: its default (the actuated joints in actuator order) comes from it
    Param('joints', [''], 'command order of effort_controller/commands (a permutation of the actuated joints)',
          read_only=True, default_doc='from the model'),
])
