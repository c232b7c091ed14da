"""The Gymnasium environment: Gymnasium's own checker, determinism for a seed, and the
rewards of a hold policy against the constant-speed closed loop of the same seed (an
independent route: `lcv.simulate`)."""

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from lcv.gym import SortingLineEnv  # noqa: E402


def test_gymnasium_checker_passes():
    check_env(SortingLineEnv("paper-2mat", episode_steps=50), skip_render_check=True)
    check_env(SortingLineEnv("paper-2mat", episode_steps=50, observation="truth", plant="items"), skip_render_check=True)


def rollout(env, seed, policy, steps):
    obs, _ = env.reset(seed=seed)
    rewards, observations = [], [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(policy(obs))
        rewards.append(r)
        observations.append(obs)
        if term or trunc:
            break
    return rewards, observations


def test_same_seed_same_episode():
    env = SortingLineEnv("paper-2mat", episode_steps=120)
    a = rollout(env, 5, lambda o: np.array([0.01]), 120)
    b = rollout(env, 5, lambda o: np.array([0.01]), 120)
    assert a[0] == b[0]
    assert all(np.array_equal(x, y) for x, y in zip(a[1], b[1]))
    c = rollout(env, 6, lambda o: np.array([0.01]), 120)
    assert a[0] != c[0]


def test_hold_policy_earns_what_the_constant_closed_loop_earns():
    import lcv

    steps = 180
    env = SortingLineEnv("paper-2mat", episode_steps=steps, observation="truth")
    env.reset(options={"line_seed": 3})
    total, n, trunc = 0.0, 0, False
    while not trunc:
        _, r, _, trunc, _ = env.step(np.array([0.0]))
        total += r
        n += 1
    assert n == steps
    log = lcv.simulate("paper-2mat", controller="constant", hours=0.05, seed=3, observer="truth")
    assert math.isclose(total, sum(s["value"] for s in log["steps"]), rel_tol=1e-12)


def test_actions_are_clamped_to_the_acceleration_limits():
    env = SortingLineEnv("paper-2mat", episode_steps=10)
    obs, _ = env.reset(seed=1)
    lo, hi = env.action_space.low[0], env.action_space.high[0]
    r0 = obs[-1]
    obs, *_ = env.step(np.array([100.0]))
    assert math.isclose(obs[-1], r0 + hi, rel_tol=1e-12)
    obs, *_ = env.step(np.array([-100.0]))
    assert math.isclose(obs[-1], r0 + hi + lo, rel_tol=1e-12, abs_tol=1e-12)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([float("nan")]))
