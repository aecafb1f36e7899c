"""Domain randomisation wrapper: model scaling per episode, action delay, observation noise, config checks,
and that training randomises its own env only (never the evaluation env)."""
import gymnasium as gym
import numpy as np
import pytest

from policies.config import ConfigError, load_config
from policies.envs import make_env
from policies.randomization import DomainRandomization, find_randomization, parse_randomize, randomize


class EchoEnv(gym.Env):
    """Observation = the last action applied (then Gaussian draws from its own seeded RNG with `obs_scale`)."""
    def __init__(self, dim=3, obs_scale=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        self.action_space = gym.spaces.Box(-10.0, 10.0, (dim,), np.float64)
        self.obs_scale = obs_scale
        self.applied = []

    def _obs(self, a):
        if self.obs_scale is None:
            return np.array(a, dtype=np.float64)
        return self.np_random.normal(0.0, self.obs_scale)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs(np.zeros(3)), {}

    def step(self, action):
        self.applied.append(np.array(action))
        return self._obs(action), 0.0, False, False, {}


def test_mass_and_friction_are_resampled_each_episode_from_the_nominal_model():
    env = DomainRandomization(gym.make('Hopper-v5'), mass_scale=[0.8, 1.2], friction_scale=[0.7, 1.3])
    model = env.unwrapped.model
    mass0, inertia0, friction0 = model.body_mass.copy(), model.body_inertia.copy(), model.geom_friction.copy()
    drawn = []
    for i in range(4):
        _, info = env.reset(seed=10) if i == 0 else env.reset()
        s, f = info['randomization']['mass_scale'], info['randomization']['friction_scale']
        assert 0.8 <= s <= 1.2 and 0.7 <= f <= 1.3
        # scaled from the nominal copy each time, never compounded
        np.testing.assert_allclose(model.body_mass, mass0 * s, rtol=1e-12)
        np.testing.assert_allclose(model.body_inertia, inertia0 * s, rtol=1e-12)
        np.testing.assert_allclose(model.geom_friction, friction0 * f, rtol=1e-12)
        drawn.append((s, f))
    assert len(set(drawn)) == 4
    # the same seed draws the same episodes in a fresh env; another seed other ones
    again = DomainRandomization(gym.make('Hopper-v5'), mass_scale=[0.8, 1.2], friction_scale=[0.7, 1.3])
    infos = [again.reset(seed=10 if i == 0 else None)[1]['randomization'] for i in range(4)]
    assert [(d['mass_scale'], d['friction_scale']) for d in infos] == drawn
    assert again.reset(seed=11)[1]['randomization']['mass_scale'] != drawn[0][0]


def test_a_fixed_scale_changes_the_dynamics_and_the_observation_reflects_the_model():
    nominal = gym.make('Humanoid-v5')
    heavy = DomainRandomization(gym.make('Humanoid-v5'), mass_scale=1.2)
    obs_n, _ = nominal.reset(seed=0)
    obs_h, _ = heavy.reset(seed=0)
    # the same initial state (the draws come after the env's own reset), but the com inertia block
    # (observation 45..184) is computed with the heavier bodies
    np.testing.assert_array_equal(obs_n[:45], obs_h[:45])
    assert not np.allclose(obs_n[45:185], obs_h[45:185])
    heavy.reset(seed=0)
    heavy.reset(seed=0)
    np.testing.assert_allclose(heavy.unwrapped.model.body_mass, nominal.unwrapped.model.body_mass * 1.2)


def test_action_delay_applies_the_action_from_k_steps_before():
    inner = EchoEnv()
    env = DomainRandomization(inner, action_delay=2)
    env.reset(seed=0)
    actions = [np.full(3, float(i + 1)) for i in range(5)]
    seen = [env.step(a)[0] for a in actions]
    np.testing.assert_array_equal(seen[0], np.zeros(3))   # nothing commanded yet: zero effort
    np.testing.assert_array_equal(seen[1], np.zeros(3))
    for i in range(2, 5):
        np.testing.assert_array_equal(seen[i], actions[i - 2])
    # a new episode starts with an empty pipeline again
    env.reset()
    np.testing.assert_array_equal(env.step(np.full(3, 9.0))[0], np.zeros(3))
    # a caller that reuses its action buffer does not change what is queued
    buf = np.full(3, 4.0)
    env.step(buf)
    buf[:] = -1.0
    env.step(buf)
    np.testing.assert_array_equal(env.step(buf)[0], np.full(3, 4.0))


def test_random_delay_is_drawn_per_episode_within_its_range():
    env = DomainRandomization(EchoEnv(), action_delay=[0, 2])
    ks = [env.reset(seed=5 if i == 0 else None)[1]['randomization']['action_delay'] for i in range(30)]
    assert set(ks) == {0, 1, 2}
    env.reset(seed=5)
    k = env.episode['action_delay']
    out = [env.step(np.full(3, float(i + 1)))[0][0] for i in range(4)]
    assert out == [0.0] * k + [float(i + 1) for i in range(4 - k)]


def test_observation_noise_statistics_with_a_fixed_seed():
    std = np.array([1.0, 2.0, 0.5])
    env = DomainRandomization(EchoEnv(), obs_noise=0.05, obs_std=std)
    env.reset(seed=3)
    noise = np.array([env.step(np.zeros(3))[0] for _ in range(20000)])
    np.testing.assert_allclose(noise.mean(0), 0.0, atol=4 * 0.05 * std.max() / np.sqrt(20000))
    np.testing.assert_allclose(noise.std(0), 0.05 * std, rtol=0.03)
    # reproducible from the seed, different for another
    again = DomainRandomization(EchoEnv(), obs_noise=0.05, obs_std=std)
    again.reset(seed=3)
    np.testing.assert_array_equal(np.array([again.step(np.zeros(3))[0] for _ in range(100)]), noise[:100])
    again.reset(seed=4)
    assert not np.array_equal(again.step(np.zeros(3))[0], noise[0])


def test_observation_noise_scales_by_the_running_std_without_a_given_one():
    scale = np.array([3.0, 0.1, 1.0])
    env = DomainRandomization(EchoEnv(obs_scale=scale), obs_noise=0.5)
    env.reset(seed=0)
    clean_twin = EchoEnv(obs_scale=scale)
    clean_twin.reset(seed=0)
    for _ in range(5000):
        env.step(np.zeros(3))
    np.testing.assert_allclose(env.running.std(), scale, rtol=0.05)
    # total std = sqrt(1 + 0.5^2) x the clean one: the noise is 0.5 x the element's own spread
    obs = np.array([env.step(np.zeros(3))[0] for _ in range(20000)])
    np.testing.assert_allclose(obs.std(0), scale * np.sqrt(1.25), rtol=0.03)


def test_config_errors_name_the_key():
    assert parse_randomize(None) is None
    assert parse_randomize({'mass_scale': None, 'action_delay': None}) is None
    assert parse_randomize({'action_delay': [0, 2]})['action_delay'] == (0, 2)
    for bad, word in (({'mass': [0.8, 1.2]}, 'unknown'), ({'mass_scale': [1.2, 0.8]}, 'mass_scale'),
                      ({'friction_scale': [0.0, 1.0]}, 'friction_scale'), ({'action_delay': [0, 1.5]}, 'integers'),
                      ({'obs_noise': 'lots'}, 'obs_noise'), ({'obs_noise': -0.1}, 'obs_noise'), ([1, 2], 'mapping')):
        with pytest.raises(ConfigError, match=word):
            parse_randomize(bad)
    with pytest.raises(ConfigError, match='MuJoCo'):
        randomize(gym.make('Pendulum-v1'), {'mass_scale': [0.9, 1.1]})


def test_default_config_is_off_and_make_env_leaves_unrandomised_envs_alone():
    cfg = load_config('td3', 'Hopper-v5')
    assert set(cfg['randomize']) == {'mass_scale', 'friction_scale', 'obs_noise', 'action_delay'}
    assert find_randomization(make_env('Hopper-v5', randomize=cfg['randomize'])) is None
    assert find_randomization(make_env('Hopper-v5')) is None
    assert find_randomization(make_env('Hopper-v5', randomize={'action_delay': 1})) is not None


def test_training_randomises_its_env_only_and_the_manifest_records_it(tmp_path, monkeypatch):
    import policies.ddpg as ddpg
    from policies.checkpoint import load_manifest
    made, evaluated = [], []
    real_make_env, real_training_env, real_evaluate = ddpg.make_env, ddpg.make_training_env, ddpg.evaluate

    def recording_make_env(*a, **kw):
        made.append(real_make_env(*a, **kw))
        return made[-1]

    def recording_training_env(*a, **kw):
        made.append(real_training_env(*a, **kw))
        return made[-1]

    def recording_evaluate(policy, env, *a, **kw):
        evaluated.append(env)
        return real_evaluate(policy, env, *a, **kw)
    monkeypatch.setattr(ddpg, 'make_env', recording_make_env)
    monkeypatch.setattr(ddpg, 'make_training_env', recording_training_env)
    monkeypatch.setattr(ddpg, 'evaluate', recording_evaluate)
    rand = {'mass_scale': [0.8, 1.2], 'friction_scale': [0.7, 1.3], 'obs_noise': [0.0, 0.05],
            'action_delay': [0, 2]}
    cfg = load_config('td3', 'InvertedPendulum-v5', sets=[
        'total_steps=300', 'learning_starts=100', 'eval_every=150', 'eval_episodes=1', 'hidden=[16,16]',
        'tensorboard=false', 'save_replay=false', 'checkpoint_every=1000000'])
    cfg['randomize'] = rand
    cfg.update(run_dir=str(tmp_path / 'run'), progress=False)
    final = ddpg.train(cfg)
    train_env = find_randomization(made[0])
    assert train_env is not None and train_env.running.count > 300   # it stepped the whole run
    assert evaluated and all(find_randomization(e) is None for e in evaluated)
    assert all(e is not made[0] for e in evaluated)
    # the evaluation env's model is the nominal one although the training env's was scaled
    nominal = gym.make('InvertedPendulum-v5').unwrapped.model
    np.testing.assert_array_equal(evaluated[0].unwrapped.model.body_mass, nominal.body_mass)
    assert not np.array_equal(made[0].unwrapped.model.body_mass, nominal.body_mass)
    assert load_manifest(final)['config']['randomize'] == rand
