"""Unit tests of sim_bridge.spec: env specs, effort <-> ctrl, and observation rebuilt from ROS-side fields."""
import json

import gymnasium as gym
import numpy as np
import pytest

from sim_bridge import spec as S


def ros_view(env):
    """What joint_states + odom would carry for the env's current state (as the bridge publishes it)."""
    m, d = env.unwrapped.model, env.unwrapped.data
    names, pos, vel, eff = [], [], [], []
    for j in S.one_dof_joints(m):
        names.append(S.joint_name(m, j))
        pos.append(d.qpos[m.jnt_qposadr[j]])
        vel.append(d.qvel[m.jnt_dofadr[j]])
        eff.append(d.qfrc_actuator[m.jnt_dofadr[j]])
    odom = None
    fj = S.free_joint(m)
    if fj is not None:
        qa, va = m.jnt_qposadr[fj], m.jnt_dofadr[fj]
        odom = S.odom_from_free_joint(d.qpos[qa:qa + 7], d.qvel[va:va + 6])
    return names, np.array(pos), np.array(vel), np.array(eff), odom


def run_and_compare(env_id, kwargs, steps, exact, seed=3, shuffle=False):
    env = gym.make(env_id, **kwargs)
    sp = S.env_spec_from_env(env)
    json.dumps(sp)  # JSON-able
    builder = S.ObservationBuilder(sp['observation_spec'])
    assert builder.ros_observable
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    worst = 0.0
    for t in range(steps):
        names, pos, vel, eff, odom = ros_view(env)
        if shuffle:
            p = rng.permutation(len(names))
            names, pos, vel, eff = [names[i] for i in p], pos[p], vel[p], eff[p]
        rebuilt = builder.build(names, pos, vel, eff, odom=odom)
        if exact:
            assert rebuilt.tobytes() == np.asarray(obs, dtype=np.float64).tobytes(), (env_id, t)
        else:
            worst = max(worst, float(np.max(np.abs(rebuilt - obs) / np.maximum(1.0, np.abs(obs)))))
        obs, _, term, trunc, _ = env.step(env.action_space.sample() if t % 3 else env.action_space.high)
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return worst


@pytest.mark.parametrize('env_id', ['Hopper-v5', 'HalfCheetah-v5', 'InvertedPendulum-v5', 'Walker2d-v5',
                                    'Swimmer-v5'])
def test_observation_rebuilt_exactly(env_id):
    run_and_compare(env_id, {}, 60, exact=True, shuffle=True)


def test_observation_with_positions_included():
    run_and_compare('Hopper-v5', {'exclude_current_positions_from_observation': False}, 30, exact=True)


def test_ant_floating_base_to_1e9():
    worst = run_and_compare('Ant-v5', {'include_cfrc_ext_in_observation': False}, 60, exact=False)
    assert worst < 1e-9


def test_humanoid_qpos_qvel_and_effort_elements():
    kw = dict(include_cinert_in_observation=False, include_cvel_in_observation=False,
              include_cfrc_ext_in_observation=False)
    worst = run_and_compare('Humanoid-v5', kw, 20, exact=False)
    assert worst < 1e-9


def test_trig_envs_close():
    for env_id in ['InvertedDoublePendulum-v5', 'Reacher-v5']:
        sp = S.env_spec(env_id, {})
        assert not sp['observation_spec']['ros_observable']  # qfrc_constraint / fingertip are extras
        env = gym.make(env_id)
        obs, _ = env.reset(seed=1)
        names, pos, vel, eff, odom = ros_view(env)
        b = S.ObservationBuilder(sp['observation_spec'])
        rebuilt = b.build(names, pos, vel, eff, odom=odom, extra=obs[b.extra_index])
        np.testing.assert_allclose(rebuilt, obs, rtol=0, atol=1e-12)
        env.close()


def test_extras_marked_not_observable():
    sp = S.env_spec('Ant-v5', {})
    obs = sp['observation_spec']
    assert obs['dim'] == 105 and not obs['ros_observable']
    assert sum(e['source'] == 'extra' for e in obs['elements']) == 78
    assert S.env_spec('Ant-v5', {'include_cfrc_ext_in_observation': False})['observation_spec']['ros_observable']


def test_hopper_spec_contents():
    sp = S.env_spec('Hopper-v5', None)
    a, o = sp['action_spec'], sp['observation_spec']
    assert a['joints'] == ['thigh_joint', 'leg_joint', 'foot_joint']
    assert a['gear'] == [200.0, 200.0, 200.0]
    assert a['ctrl_range'] == [[-1.0, 1.0]] * 3 and a['effort_range'] == [[-200.0, 200.0]] * 3
    assert a['units'] == ['N·m'] * 3 and a['low'] == [-1.0] * 3
    assert o['dim'] == 11
    assert o['elements'][0] == {'source': 'joint_states', 'joint': 'rootz', 'field': 'position', 'index': 0}
    assert o['elements'][5]['clip'] == [-10.0, 10.0] and o['elements'][5]['field'] == 'velocity'
    assert S.observation_labels(o)[0] == 'rootz.position'


def test_ant_actuator_order_and_odom_fields():
    a = S.env_spec('Ant-v5', {})['action_spec']
    assert a['joints'][:2] == ['hip_4', 'ankle_4']  # actuator order, not joint order
    o = S.env_spec('Ant-v5', {'include_cfrc_ext_in_observation': False})['observation_spec']
    fields = [e.get('field') for e in o['elements'][:5]]
    assert fields == ['pose.position.z', 'pose.orientation.w', 'pose.orientation.x', 'pose.orientation.y',
                      'pose.orientation.z']
    assert o['elements'][13]['field'] == 'world_linear_velocity.x'
    assert o['elements'][16]['field'] == 'twist.angular.x'


def test_effort_ctrl_conversion_and_clamp():
    a = S.env_spec('HalfCheetah-v5', {})['action_spec']
    gear = np.array(a['gear'])
    ctrl = np.array([0.5, -0.25, 1.0, -1.0, 0.0, 0.125])
    eff = S.ctrl_to_effort(a, ctrl)
    np.testing.assert_array_equal(eff, ctrl * gear)
    np.testing.assert_array_equal(S.effort_to_ctrl(a, eff), eff / gear)
    big = S.effort_to_ctrl(a, gear * 5.0)
    np.testing.assert_array_equal(big, np.ones(6))
    np.testing.assert_array_equal(S.effort_to_ctrl(a, -gear * 5.0), -np.ones(6))


def test_odom_roundtrip_and_frames():
    rng = np.random.default_rng(1)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    qpos = np.concatenate([[1.0, 2.0, 0.5], q])
    qvel = rng.normal(size=6)
    od = S.odom_from_free_joint(qpos, qvel)
    # twist.linear is in base_link: rotating it to world gives MuJoCo's world-frame qvel[0:3]
    np.testing.assert_allclose(S.quat_to_matrix(*q) @ od['linear'], qvel[:3], atol=1e-14)
    np.testing.assert_array_equal(od['angular'], qvel[3:])
    qp2, qv2 = S.free_joint_from_odom(od)
    np.testing.assert_array_equal(qp2, qpos)
    np.testing.assert_allclose(qv2, qvel, atol=1e-14)
    import mujoco
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, q)
    np.testing.assert_allclose(mat.reshape(3, 3), S.quat_to_matrix(*q), atol=1e-15)


def test_free_joint_velocity_convention_matches_mujoco():
    """MuJoCo free joint: qvel[0:3] world-frame linear, qvel[3:6] body-frame angular (what spec assumes)."""
    import mujoco
    m = mujoco.MjModel.from_xml_string("""<mujoco><option gravity="0 0 0"/><worldbody>
        <body name="base" quat="0.70710678 0.70710678 0 0"><freejoint/><geom size=".1"/></body>
        </worldbody></mujoco>""")
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    d.qpos[3:7] = [0.70710678118654757, 0.70710678118654757, 0, 0]  # base rotated 90 deg about world x
    d.qvel[:] = [1.0, 0, 0, 0, 0, 2.0]  # world +x, spin about the BODY z axis (= world -y)
    mujoco.mj_forward(m, d)
    p0 = d.qpos[:3].copy()
    for _ in range(10):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose((d.qpos[:3] - p0) / (10 * m.opt.timestep), [1.0, 0, 0], atol=1e-9)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, 1, vel, 0)  # world frame: [angular, linear]
    np.testing.assert_allclose(vel[:3], [0, -2.0, 0], atol=1e-9)
    od = S.odom_from_free_joint(d.qpos, d.qvel)
    np.testing.assert_allclose(od['linear'], S.quat_to_matrix(*d.qpos[3:7]).T @ [1.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(od['angular'], [0, 0, 2.0], atol=1e-12)


def test_missing_duplicate_joints_and_bad_lengths():
    o = S.env_spec('Hopper-v5', {})['observation_spec']
    b = S.ObservationBuilder(o)
    names = ['rootx', 'rootz', 'rooty', 'thigh_joint', 'leg_joint', 'foot_joint']
    z = np.zeros(6)
    b.build(names, z, z)
    with pytest.raises(KeyError):
        b.build(names[:-1], z[:-1], z[:-1])
    with pytest.raises(KeyError):
        b.build(names[:-1] + ['thigh_joint'], z, z)
    with pytest.raises(ValueError):
        b.build(names, z[:-1], z)
    # extra joints are ignored
    out = b.build(names + ['other'], np.arange(7.0), np.arange(7.0))
    assert out[0] == 1.0


def test_model_file_spec_and_errors(tmp_path):
    xml = tmp_path / 'arm.xml'
    xml.write_text("""<mujoco><worldbody><body><joint name="j1" type="hinge"/><geom size=".1"/>
      <body pos="0 0 .5"><joint name="j2" type="slide" axis="1 0 0"/><geom size=".1"/></body></body>
      </worldbody><actuator><motor joint="j2" gear="3" ctrlrange="-2 2" ctrllimited="true"/>
      <motor joint="j1" gear="-5"/></actuator></mujoco>""")
    sp = S.env_spec(str(xml))
    a = sp['action_spec']
    assert a['joints'] == ['j2', 'j1'] and a['units'] == ['N', 'N·m']
    assert a['effort_range'][0] == [-6.0, 6.0] and a['ctrl_range'][1] == [None, None]
    assert sp['observation_spec']['dim'] == 4
    with pytest.raises(S.SpecError, match='does not exist'):
        S.env_spec(str(tmp_path / 'nope.xml'))
    bad = tmp_path / 'bad.xml'
    bad.write_text('<mujoco><worldbody><body><joint type="hinge"/></worldbody>')
    with pytest.raises(S.SpecError, match='does not parse'):
        S.env_spec(str(bad))


def test_unknown_layout_is_marked_not_guessed():
    # Humanoid-v4's extras differ from v5's: the spec says "unknown" rather than describing it wrongly
    o = S.env_spec('Humanoid-v4', {})['observation_spec']
    assert o['dim'] == 376 and not o['ros_observable'] and o['layout'].startswith('unknown')
    assert S.env_spec('Ant-v4', {})['observation_spec']['ros_observable']  # v4 Ant: qpos/qvel only


def test_rendered_envs_follow_the_body_with_the_models_track_camera():
    # frame strips and `detctl eval --video`: Gymnasium's default free camera stays where the episode began
    import mujoco
    from policies.envs import make_env
    for env_id in ('Hopper-v5', 'Ant-v5'):
        env = make_env(env_id, render_mode='rgb_array')
        u = env.unwrapped
        assert u.mujoco_renderer.camera_id == mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_CAMERA, 'track') >= 0
        env.close()
    env = make_env('Hopper-v5')  # no rendering: untouched
    assert env.unwrapped.mujoco_renderer.camera_id == -1
    env.close()
