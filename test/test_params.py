"""detctl_ros.params: one table per node, declared with full descriptors, read into one typed object.

The table's checks, typed object and descriptors are pure; the last tests declare a table on a real rclpy node
(in process, its parameters set through the node's API, no topic or service traffic)."""
import dataclasses
import math

import pytest
import rclpy
from rclpy.parameter import Parameter

from detctl_ros.params import Param, ParamError, ParamTable
from detctl_ros.policy_node_params import POLICY_NODE_PARAMS
from detctl_ros.sim_bridge_params import SIM_BRIDGE_PARAMS
from detctl_ros.trainer_node_params import TRAINER_NODE_PARAMS

TABLE = ParamTable('demo_node', [
    Param('mode', 'lockstep', 'how to step', choices=('lockstep', 'realtime'), read_only=True),
    Param('timeout', 0.5, 'seconds', range=(0.0, 10.0)),
    Param('depth', 10, 'a depth', range=(1, None)),
    Param('joints', [''], 'joint order', default_doc='from the model'),
    Param('limits', [0.0], 'per joint'),
    Param('verbose', False, 'log more'),
    Param('stop', 'zero', 'how to stop', choices=('zero', 'damping', 'hold')),
])


def test_types_come_from_the_defaults():
    assert [p.type for p in TABLE] == ['string', 'double', 'integer', 'string[]', 'double[]', 'bool', 'string']
    with pytest.raises(ValueError, match='array default needs one element'):
        Param('empty', [], 'no element says the type')
    with pytest.raises(ValueError, match='no description'):
        Param('x', 1, '')
    with pytest.raises(ValueError, match='not one of its choices'):
        Param('x', 'c', 'bad default', choices=('a', 'b'))
    with pytest.raises(ValueError, match='must be >= 1'):
        Param('x', 0, 'default outside its range', range=(1, None))
    with pytest.raises(ValueError, match='range needs a number'):
        Param('x', 'a', 'text has no range', range=(0, 1))
    with pytest.raises(ValueError, match='listed twice'):
        ParamTable('n', [Param('a', 1, 'one'), Param('a', 2, 'two')])


def test_choices_and_ranges_are_refused_with_the_reason():
    assert TABLE['mode'].problem('fast') == "mode must be 'lockstep' or 'realtime', got 'fast'"
    assert TABLE['stop'].problem('brake') == "stop must be one of 'zero', 'damping', 'hold', got 'brake'"
    assert TABLE['timeout'].problem(10.5) == 'timeout must be [0, 10], got 10.5'
    assert TABLE['timeout'].problem(math.nan) is not None
    assert TABLE['depth'].problem(0) == 'depth must be >= 1, got 0'
    assert TABLE['depth'].problem(1) is None and TABLE['timeout'].problem(10.0) is None
    why = TABLE.refusal({'mode': 'x', 'depth': 0, 'verbose': True, 'not_ours': 'anything'})
    assert why == "mode must be 'lockstep' or 'realtime', got 'x'; depth must be >= 1, got 0"
    assert TABLE.refusal([('mode', 'realtime'), ('timeout', 2.0)]) is None


def test_values_are_one_frozen_typed_object_and_follow_accepted_changes():
    v = TABLE.defaults(joints=['a', 'b'])
    assert (v.mode, v.timeout, v.depth, v.joints, v.limits) == ('lockstep', 0.5, 10, ('a', 'b'), (0.0,))
    assert [f.name for f in dataclasses.fields(v)] == TABLE.names
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.timeout = 1.0
    w = TABLE.updated(v, [Parameter('timeout', value=2.0), Parameter('limits', value=[1.0, 2.0])])
    assert (w.timeout, w.limits, v.timeout) == (2.0, (1.0, 2.0), 0.5)  # the old object is unchanged
    assert TABLE.updated(w, {'someone_elses': 1}) is w
    with pytest.raises(ParamError, match="mode must be 'lockstep' or 'realtime'"):
        TABLE.values({**dataclasses.asdict(v), 'mode': 'fast'})
    with pytest.raises(ParamError, match='not given: verbose'):
        TABLE.values({k: x for k, x in dataclasses.asdict(v).items() if k != 'verbose'})


def test_descriptors_carry_type_range_choices_and_read_only():
    from rcl_interfaces.msg import ParameterType
    d = TABLE['mode'].descriptor()
    assert (d.type, d.read_only, d.additional_constraints) == (
        ParameterType.PARAMETER_STRING, True, "one of 'lockstep', 'realtime'")
    d = TABLE['timeout'].descriptor()
    assert d.type == ParameterType.PARAMETER_DOUBLE and not d.read_only and d.description == 'seconds'
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 10.0)
    d = TABLE['depth'].descriptor()
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 2 ** 63 - 1)
    assert TABLE['joints'].descriptor().type == ParameterType.PARAMETER_STRING_ARRAY
    assert TABLE['limits'].descriptor().type == ParameterType.PARAMETER_DOUBLE_ARRAY


@pytest.mark.parametrize('table', [POLICY_NODE_PARAMS, SIM_BRIDGE_PARAMS, TRAINER_NODE_PARAMS],
                         ids=lambda t: t.node)
def test_the_node_tables_hold_their_defaults(table):
    values = table.defaults()
    assert all(p.description for p in table)
    assert all(p.problem(p.default) is None for p in table)
    assert isinstance(values, table.Values)


@pytest.fixture
def ros_context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(ctx, **overrides):
    return rclpy.create_node('param_probe', context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])


def test_declared_on_a_node_with_descriptors_and_read_at_once(ros_context):
    node = _node(ros_context, timeout=3.0, joints=['x'])
    try:
        TABLE.declare(node, names=[n for n in TABLE.names if n != 'limits'])
        TABLE.declare(node, names=['limits'], defaults={'limits': [5.0, 6.0]})  # a default known only at start
        assert set(TABLE.names) <= set(node._parameters)
        d = node.describe_parameter('timeout')
        assert d.floating_point_range[0].to_value == 10.0 and d.description == 'seconds'
        assert node.describe_parameter('mode').read_only
        v = TABLE.read(node)
        assert (v.timeout, v.joints, v.limits, v.mode) == (3.0, ('x',), (5.0, 6.0), 'lockstep')
    finally:
        node.destroy_node()


@pytest.mark.parametrize('overrides,message', [
    ({'mode': 'fast'}, "demo_node: mode must be 'lockstep' or 'realtime', got 'fast'"),
    ({'timeout': 11.0}, 'parameter timeout'),
    ({'depth': 0}, 'parameter depth'),
    ({'timeout': 'soon'}, 'parameter timeout'),  # wrong type
])
def test_a_bad_value_at_start_is_a_param_error_naming_it(ros_context, overrides, message):
    node = _node(ros_context, **overrides)
    try:
        with pytest.raises(ParamError, match=message):
            TABLE.declare(node)
    finally:
        node.destroy_node()


def test_a_bad_change_is_refused_with_its_reason_and_a_good_one_updates_the_typed_object(ros_context):
    from rcl_interfaces.msg import SetParametersResult
    node = _node(ros_context)
    seen = {'values': None, 'asked': []}
    try:
        TABLE.declare(node)
        seen['values'] = TABLE.read(node)

        def node_rule(params):  # the node's own rule: asked only about what the table let through
            seen['asked'] += [p.name for p in params]
            ok = all(p.name != 'verbose' for p in params)
            return SetParametersResult(successful=ok, reason='' if ok else 'verbose is read at configure')
        TABLE.bind(node, node_rule)
        node.add_post_set_parameters_callback(lambda ps: seen.update(values=TABLE.updated(seen['values'], ps)))
        res = node.set_parameters([Parameter('stop', value='brake')])[0]
        assert not res.successful and "stop must be one of 'zero', 'damping', 'hold', got 'brake'" in res.reason
        assert seen['asked'] == []
        res = node.set_parameters([Parameter('timeout', value=99.0)])[0]
        assert not res.successful and 'out of range' in res.reason  # rclpy's own range check
        assert not node.set_parameters([Parameter('mode', value='realtime')])[0].successful  # read-only
        res = node.set_parameters([Parameter('verbose', value=True)])[0]
        assert not res.successful and res.reason == 'verbose is read at configure'
        assert node.set_parameters([Parameter('stop', value='damping'), Parameter('timeout', value=2.5)])[1].successful
        assert (seen['values'].stop, seen['values'].timeout, seen['values'].verbose) == ('damping', 2.5, False)
        assert node.get_parameter('stop').value == 'damping'
    finally:
        node.destroy_node()
