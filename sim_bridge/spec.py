"""Env spec: where every observation element and every action comes from on ROS topics.

`env_spec(env_id, env_kwargs)` describes a Gymnasium MuJoCo env (or a plain MJCF file) as two JSON-able
dicts (docs/CONTRACTS.md "Env spec"):

- `action_spec`: actuated joints in actuator order, gear, ctrl range, effort range (= ctrl range x gear) and
  units. `ctrl_to_effort` / `effort_to_ctrl` are the ONLY effort <-> ctrl conversion in the project, so the
  topic path (bridge) and offline evaluation apply bit-identical ctrl.
- `observation_spec`: one element per observation entry, in order, saying which topic field it is read
  from, plus an optional `transform` (sin/cos) and `clip` exactly as the Gymnasium env applies them.
  `build_observation` rebuilds the Gymnasium observation from joint_states + odom.

Floating base (free joint) convention. MuJoCo/Gymnasium: qpos[0:3] world position, qpos[3:7] quaternion
(w, x, y, z), qvel[0:3] linear velocity in the WORLD frame, qvel[3:6] angular velocity in the BODY frame.
nav_msgs/Odometry (REP 105): pose of base_link in `odom` (= MuJoCo world), twist expressed in
child_frame_id = base_link. So the bridge publishes twist.linear = R(q)^T qvel[0:3] and
twist.angular = qvel[3:6]; observation elements that want Gymnasium's world-frame linear velocity name the
field `world_linear_velocity.{x,y,z}`, meaning R(pose.orientation) @ twist.linear (computed by
`build_observation`). Round trip error is ~1e-16 relative (rotation there and back).
"""
from __future__ import annotations

import math
import os

import numpy as np

# mujoco joint types (mjtJoint): free, ball, slide, hinge
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_AXES = ('x', 'y', 'z')
_QUAT = ('w', 'x', 'y', 'z')  # MuJoCo quaternion order

# Envs whose observation is qpos[skip:] (optionally clipped qvel) followed by qvel.
_QPOS_QVEL_ENVS = {
    'HopperEnv': (1, (-10.0, 10.0)),
    'Walker2dEnv': (1, (-10.0, 10.0)),
    'HalfCheetahEnv': (1, None),
    'SwimmerEnv': (2, None),
    'AntEnv': (2, None),
    'HumanoidEnv': (2, None),
    'HumanoidStandupEnv': (2, None),
    'InvertedPendulumEnv': (0, None),
}


class SpecError(ValueError):
    """The env or model cannot be described (unknown layout, missing file, parse error)."""


# ---------------------------------------------------------------------------------------------- models
def _name(model, objtype, i):
    import mujoco
    return mujoco.mj_id2name(model, objtype, i) or f'{objtype.name.lower()}{i}'


def joint_name(model, j):
    import mujoco
    return _name(model, mujoco.mjtObj.mjOBJ_JOINT, j)


def body_name(model, b):
    import mujoco
    return _name(model, mujoco.mjtObj.mjOBJ_BODY, b)


def load_model_file(path):
    """MjModel from an MJCF/URDF file, with a clear SpecError if missing or unparsable."""
    import mujoco
    if not os.path.isfile(path):
        raise SpecError(f'model file {path!r} does not exist')
    try:
        return mujoco.MjModel.from_xml_path(path)
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise SpecError(f'model file {path!r} does not parse: {e}') from e


def one_dof_joints(model):
    """Indices of hinge/slide joints in model order: what joint_states carries."""
    return [j for j in range(model.njnt) if model.jnt_type[j] in (_HINGE, _SLIDE)]


def free_joint(model):
    """Index of the (single, root) free joint, or None."""
    free = [j for j in range(model.njnt) if model.jnt_type[j] == _FREE]
    if len(free) > 1:
        raise SpecError('models with more than one free joint are not supported (odom has one base)')
    return free[0] if free else None


def action_spec_from_model(model, action_space=None):
    import mujoco
    joints, actuators, gear, ctrl_range, units = [], [], [], [], []
    for a in range(model.nu):
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise SpecError(f'actuator {a} does not drive a joint; only joint actuators map to efforts')
        j = int(model.actuator_trnid[a, 0])
        if model.jnt_type[j] not in (_HINGE, _SLIDE):
            raise SpecError(f'actuator {a} drives multi-DoF joint {joint_name(model, j)!r}')
        joints.append(joint_name(model, j))
        actuators.append(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a))
        g = float(model.actuator_gear[a, 0])
        if g == 0.0:
            raise SpecError(f'actuator {actuators[-1]!r} has zero gear')
        gear.append(g)
        if model.actuator_ctrllimited[a]:
            lo, hi = (float(v) for v in model.actuator_ctrlrange[a])
        else:
            lo, hi = -math.inf, math.inf
        ctrl_range.append([lo, hi])
        units.append('N·m' if model.jnt_type[j] == _HINGE else 'N')
    effort_range = [sorted([lo * g, hi * g]) for (lo, hi), g in zip(ctrl_range, gear)]
    if action_space is not None:
        low, high = [float(v) for v in action_space.low], [float(v) for v in action_space.high]
    else:
        low, high = [r[0] for r in ctrl_range], [r[1] for r in ctrl_range]
    # JSON has no infinity: unbounded entries are written as null.
    fin = lambda v: v if math.isfinite(v) else None
    return {
        'joints': joints, 'actuators': actuators, 'gear': gear,
        'ctrl_range': [[fin(lo), fin(hi)] for lo, hi in ctrl_range],
        'effort_range': [[fin(lo), fin(hi)] for lo, hi in effort_range],
        'units': units, 'low': [fin(v) for v in low], 'high': [fin(v) for v in high],
    }


# ------------------------------------------------------------------------------------- obs elements
def _qpos_elements(model, j):
    """Elements for the qpos entries of joint j, in qpos order."""
    t = model.jnt_type[j]
    if t in (_HINGE, _SLIDE):
        return [{'source': 'joint_states', 'joint': joint_name(model, j), 'field': 'position'}]
    if t == _FREE:
        return ([{'source': 'odom', 'field': f'pose.position.{a}'} for a in _AXES]
                + [{'source': 'odom', 'field': f'pose.orientation.{a}'} for a in _QUAT])
    return [{'source': 'extra', 'name': f'qpos[{joint_name(model, j)}][{k}]'} for k in range(4)]


def _qvel_elements(model, j):
    t = model.jnt_type[j]
    if t in (_HINGE, _SLIDE):
        return [{'source': 'joint_states', 'joint': joint_name(model, j), 'field': 'velocity'}]
    if t == _FREE:
        return ([{'source': 'odom', 'field': f'world_linear_velocity.{a}'} for a in _AXES]
                + [{'source': 'odom', 'field': f'twist.angular.{a}'} for a in _AXES])
    return [{'source': 'extra', 'name': f'qvel[{joint_name(model, j)}][{k}]'} for k in range(3)]


def _per_index(model, per_joint, size, adr):
    out = [None] * size
    for j in range(model.njnt):
        for k, el in enumerate(per_joint(model, j)):
            out[adr[j] + k] = el
    return out


def qpos_elements(model):
    return _per_index(model, _qpos_elements, model.nq, model.jnt_qposadr)


def qvel_elements(model):
    return _per_index(model, _qvel_elements, model.nv, model.jnt_dofadr)


def _with(el, **kw):
    return {**el, **kw}


def _extra(name, count):
    return [{'source': 'extra', 'name': f'{name}[{i}]'} for i in range(count)]


def _body_rows(model, name, width, first_body=1):
    return [{'source': 'extra', 'name': f'{name}[{body_name(model, b)}][{k}]'}
            for b in range(first_body, model.nbody) for k in range(width)]


def _gym_elements(env):
    """Observation elements for a Gymnasium MuJoCo env instance (its unwrapped class decides)."""
    u = env.unwrapped
    m = u.model
    cls = type(u).__name__
    qp, qv = qpos_elements(m), qvel_elements(m)
    if cls in _QPOS_QVEL_ENVS:
        skip, clip = _QPOS_QVEL_ENVS[cls]
        if not getattr(u, '_exclude_current_positions_from_observation', True):
            skip = 0
        vel = [_with(e, clip=list(clip)) for e in qv] if clip else qv
        els = qp[skip:] + vel
        # v5 attribute names; v4 envs (where they differ) get their v4 meaning through getattr defaults
        flag = lambda name, default=True: bool(getattr(u, name, default))
        if cls == 'AntEnv' and flag('_include_cfrc_ext_in_observation', flag('_use_contact_forces', False)):
            lo, hi = u._contact_force_range
            els += [_with(e, clip=[lo, hi]) for e in _body_rows(m, 'cfrc_ext', 6)]
        if cls in ('HumanoidEnv', 'HumanoidStandupEnv'):
            if flag('_include_cinert_in_observation'):
                els += _body_rows(m, 'cinert', 10)
            if flag('_include_cvel_in_observation'):
                els += _body_rows(m, 'cvel', 6)
            if flag('_include_qfrc_actuator_in_observation'):
                # qfrc_actuator of the 1-DoF joints is what joint_states' effort carries.
                els += [{'source': 'joint_states', 'joint': e['joint'], 'field': 'effort'}
                        if e['source'] == 'joint_states' else _with(e, name='qfrc_actuator')
                        for e in qv[6:]]
            if flag('_include_cfrc_ext_in_observation'):
                els += _body_rows(m, 'cfrc_ext', 6)
        return els
    if cls == 'InvertedDoublePendulumEnv':
        return (qp[:1] + [_with(e, transform='sin') for e in qp[1:]]
                + [_with(e, transform='cos') for e in qp[1:]]
                + [_with(e, clip=[-10.0, 10.0]) for e in qv]
                + [_with(e, clip=[-10.0, 10.0]) for e in _extra('qfrc_constraint', 1)])
    if cls == 'ReacherEnv':
        return ([_with(e, transform='cos') for e in qp[:2]] + [_with(e, transform='sin') for e in qp[:2]]
                + qp[2:] + qv[:2] + _extra('fingertip_minus_target', 2))
    if cls == 'PusherEnv':
        return (qp[:7] + qv[:7] + _extra('com[tips_arm]', 3) + _extra('com[object]', 3)
                + _extra('com[goal]', 3))
    return None  # layout unknown


def _finish_obs_spec(elements, dim_expected=None):
    if dim_expected is not None and len(elements) != dim_expected:
        raise SpecError(f'observation spec has {len(elements)} elements, env observation has {dim_expected}')
    for i, e in enumerate(elements):
        e['index'] = i
    return {
        'dim': len(elements),
        'ros_observable': all(e['source'] != 'extra' for e in elements),
        'elements': elements,
    }


def default_observation_elements(model):
    """A plain MJCF robot's observation: qpos then qvel (free joint via odom)."""
    return qpos_elements(model) + qvel_elements(model)


def env_spec_from_env(env):
    """Spec for a live Gymnasium MuJoCo env (wrapped or not)."""
    u = env.unwrapped
    dim = int(np.prod(env.observation_space.shape))
    elements = _gym_elements(env)
    if elements is not None and len(elements) != dim:
        elements = None  # e.g. a v4 env whose extras differ from v5's: better unknown than wrong
    if elements is None:
        # an env whose layout this file does not know: the bridge still runs (its transitions carry the
        # env's own observation), but nothing can be rebuilt from topics; say so instead of guessing
        obs_spec = _finish_obs_spec([{'source': 'extra', 'name': f'obs[{i}]'} for i in range(dim)], dim)
        obs_spec['layout'] = f'unknown ({type(u).__name__})'
    else:
        obs_spec = _finish_obs_spec(elements, dim)
    return {'observation_spec': obs_spec, 'action_spec': action_spec_from_model(u.model, env.action_space)}


def model_spec(model):
    """Spec for a plain MuJoCo model (no env): observation = qpos, qvel."""
    return {'observation_spec': _finish_obs_spec(default_observation_elements(model)),
            'action_spec': action_spec_from_model(model)}


def is_model_file(env_id):
    return str(env_id).lower().endswith(('.xml', '.mjcf', '.urdf'))


def env_spec(env_id, env_kwargs=None):
    """`{"observation_spec", "action_spec"}` for a Gymnasium MuJoCo id, or for an MJCF file path."""
    if is_model_file(env_id):
        return model_spec(load_model_file(env_id))
    import gymnasium as gym
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        return env_spec_from_env(env)
    finally:
        env.close()


# ------------------------------------------------------------------------------------- effort <-> ctrl
def _bounds(pairs):
    arr = np.array([[-np.inf if lo is None else lo, np.inf if hi is None else hi] for lo, hi in pairs],
                   dtype=np.float64)
    return arr[:, 0], arr[:, 1]


class ActionMap:
    """Precomputed arrays of an action_spec (for per-step use without re-parsing the dict)."""

    def __init__(self, action_spec):
        self.joints = list(action_spec['joints'])
        self.gear = np.asarray(action_spec['gear'], dtype=np.float64)
        self.ctrl_lo, self.ctrl_hi = _bounds(action_spec['ctrl_range'])
        self.effort_lo, self.effort_hi = _bounds(action_spec['effort_range'])

    def ctrl_to_effort(self, ctrl):
        return np.asarray(ctrl, dtype=np.float64) * self.gear

    def effort_to_ctrl(self, effort):
        # clip after dividing so a clamped effort lands exactly on the ctrl bound
        return np.clip(np.asarray(effort, dtype=np.float64) / self.gear, self.ctrl_lo, self.ctrl_hi)


def ctrl_to_effort(action_spec, ctrl):
    """MuJoCo ctrl (= Gymnasium action units) -> joint effort in N·m / N: ctrl * gear."""
    return ActionMap(action_spec).ctrl_to_effort(ctrl)


def effort_to_ctrl(action_spec, effort):
    """Joint effort (N·m / N) -> MuJoCo ctrl: effort / gear, clamped to ctrl_range."""
    return ActionMap(action_spec).effort_to_ctrl(effort)


# ------------------------------------------------------------------------------------- free-joint odom
def quat_to_matrix(w, x, y, z):
    """Rotation matrix (body -> world) of a quaternion, normalised first as MuJoCo does.

    Why normalise: Gymnasium's reset noise makes qpos' quaternion non-unit; MuJoCo uses the normalised one,
    the observation carries the raw one (so odom's orientation is published raw, rotations use the unit)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


def odom_from_free_joint(qpos7, qvel6):
    """Free-joint state -> REP 105 odom fields: position, orientation (w, x, y, z), body-frame twist."""
    qpos7 = np.asarray(qpos7, dtype=np.float64)
    qvel6 = np.asarray(qvel6, dtype=np.float64)
    rot = quat_to_matrix(*qpos7[3:7])
    return {'position': qpos7[0:3].copy(), 'orientation': qpos7[3:7].copy(),
            'linear': rot.T @ qvel6[0:3], 'angular': qvel6[3:6].copy()}


def free_joint_from_odom(odom):
    """Inverse of odom_from_free_joint: (qpos7, qvel6) in MuJoCo's convention."""
    q = np.asarray(odom['orientation'], dtype=np.float64)
    rot = quat_to_matrix(*q)
    qpos = np.concatenate([np.asarray(odom['position'], dtype=np.float64), q])
    qvel = np.concatenate([rot @ np.asarray(odom['linear'], dtype=np.float64),
                           np.asarray(odom['angular'], dtype=np.float64)])
    return qpos, qvel


def odom_field(odom, field, _cache=None):
    """Value of an odom element field from an odom dict as returned by odom_from_free_joint.

    orientation is stored (w, x, y, z); a ROS consumer fills it from geometry_msgs/Quaternion fields."""
    group, axis = field.rsplit('.', 1)
    if group == 'pose.position':
        return float(odom['position'][_AXES.index(axis)])
    if group == 'pose.orientation':
        return float(odom['orientation'][_QUAT.index(axis)])
    if group == 'twist.linear':
        return float(odom['linear'][_AXES.index(axis)])
    if group == 'twist.angular':
        return float(odom['angular'][_AXES.index(axis)])
    if group == 'world_linear_velocity':
        world = _cache.get('wlv') if _cache is not None else None
        if world is None:
            world = quat_to_matrix(*np.asarray(odom['orientation'], dtype=np.float64)) @ np.asarray(
                odom['linear'], dtype=np.float64)
            if _cache is not None:
                _cache['wlv'] = world
        return float(world[_AXES.index(axis)])
    raise SpecError(f'unknown odom field {field!r}')


# ------------------------------------------------------------------------------------- observations
class ObservationBuilder:
    """Rebuilds the Gymnasium observation from joint_states (by joint name, any order) and odom.

    Precomputes everything from the observation_spec; `build` is then a few numpy gathers. Joint maps are
    cached per joint-name tuple, so a publisher with a fixed name order pays the lookup once.
    """

    def __init__(self, observation_spec):
        self.spec = observation_spec
        self.dim = int(observation_spec['dim'])
        els = observation_spec['elements']
        if len(els) != self.dim:
            raise SpecError(f'observation_spec dim {self.dim} != {len(els)} elements')
        self.ros_observable = all(e['source'] != 'extra' for e in els)
        self.extra_index = np.array([i for i, e in enumerate(els) if e['source'] == 'extra'], dtype=np.int64)
        self.joint_index = np.array([i for i, e in enumerate(els) if e['source'] == 'joint_states'],
                                    dtype=np.int64)
        self.joint_names = [els[i]['joint'] for i in self.joint_index]
        self.joint_fields = [els[i]['field'] for i in self.joint_index]
        self.odom_index = [i for i, e in enumerate(els) if e['source'] == 'odom']
        self.odom_fields = [els[i]['field'] for i in self.odom_index]
        self.required_joints = sorted(set(self.joint_names))
        self.needs_odom = bool(self.odom_index)
        self.needs_extras = bool(len(self.extra_index))
        lo = np.full(self.dim, -np.inf)
        hi = np.full(self.dim, np.inf)
        for i, e in enumerate(els):
            if 'clip' in e:
                lo[i], hi[i] = e['clip']
        self.clip_lo, self.clip_hi = lo, hi
        self.has_clip = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        self.sin_index = np.array([i for i, e in enumerate(els) if e.get('transform') == 'sin'], dtype=np.int64)
        self.cos_index = np.array([i for i, e in enumerate(els) if e.get('transform') == 'cos'], dtype=np.int64)
        self._field_slot = {'position': 0, 'velocity': 1, 'effort': 2}
        self._cache_key = None
        self._cache_gather = None

    def _gather_for(self, names):
        """(row into stacked [position; velocity; effort] flattened) per joint element, or raises KeyError."""
        key = tuple(names)
        if key != self._cache_key:
            pos = {}
            for k, n in enumerate(names):
                if n in pos:
                    raise KeyError(f'duplicate joint name {n!r} in joint_states')
                pos[n] = k
            missing = [n for n in self.required_joints if n not in pos]
            if missing:
                raise KeyError(f'joint_states lacks joints {missing}')
            n = len(names)
            self._cache_gather = np.array([self._field_slot[f] * n + pos[j]
                                           for j, f in zip(self.joint_names, self.joint_fields)], dtype=np.int64)
            self._cache_key = key
        return self._cache_gather

    def build(self, names, position, velocity, effort=None, odom=None, extra=None):
        """Observation (float64, dim) from a joint_states message's arrays and an odom dict.

        `odom`: {'position': xyz, 'orientation': wxyz, 'linear': base_link-frame xyz, 'angular': xyz}.
        `extra`: values for 'extra' elements in order (when the caller has them), else they are NaN.
        Raises KeyError for missing/duplicate joints, ValueError for wrong array lengths or no odom.
        """
        obs = np.empty(self.dim, dtype=np.float64)
        n = len(names)
        position = np.asarray(position, dtype=np.float64)
        velocity = np.asarray(velocity, dtype=np.float64)
        need_effort = 'effort' in self.joint_fields
        if len(position) != n or len(velocity) != n:
            raise ValueError(f'joint_states has {n} names, {len(position)} positions, {len(velocity)} velocities')
        if need_effort:
            effort = np.asarray(effort if effort is not None else [], dtype=np.float64)
            if len(effort) != n:
                raise ValueError(f'joint_states has {n} names but {len(effort)} efforts')
        else:
            effort = np.zeros(n)
        if len(self.joint_index):
            stacked = np.concatenate([position, velocity, effort])
            obs[self.joint_index] = stacked[self._gather_for(names)]
        if self.odom_index:
            if odom is None:
                raise ValueError('observation needs odom (floating base) but none was given')
            cache = {}
            for i, f in zip(self.odom_index, self.odom_fields):
                obs[i] = odom_field(odom, f, cache)
        if len(self.extra_index):
            obs[self.extra_index] = np.nan if extra is None else np.asarray(extra, dtype=np.float64)
        # same operations as the Gymnasium envs: transforms of qpos entries, then clip
        if len(self.sin_index) or len(self.cos_index):
            raw = obs.copy()
            obs[self.sin_index] = np.sin(raw[self.sin_index])
            obs[self.cos_index] = np.cos(raw[self.cos_index])
        if self.has_clip:
            np.clip(obs, self.clip_lo, self.clip_hi, out=obs)
        return obs


def build_observation(observation_spec, joints, odom=None, extra=None):
    """Pure one-shot form: `joints` maps joint name -> (position, velocity[, effort])."""
    names = list(joints)
    vals = [tuple(joints[n]) + (0.0,) * (3 - len(joints[n])) for n in names]
    pos, vel, eff = (np.array([v[k] for v in vals], dtype=np.float64) for k in range(3))
    return ObservationBuilder(observation_spec).build(names, pos, vel, eff, odom=odom, extra=extra)


def observation_labels(observation_spec):
    """Short human-readable label per observation element, e.g. 'thigh_joint.velocity'."""
    out = []
    for e in observation_spec['elements']:
        if e['source'] == 'joint_states':
            s = f"{e['joint']}.{e['field']}"
        elif e['source'] == 'odom':
            s = f"odom.{e['field']}"
        else:
            s = e['name']
        if 'transform' in e:
            s = f"{e['transform']}({s})"
        out.append(s)
    return out
