"""The Gymnasium environments flown: Gymnasium's checker, and tubefly's stack as the policy."""

import warnings

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import tubefly.envs as te


@pytest.mark.parametrize(
    "make",
    [
        lambda: te.TrackEnv(overrides={"mission": {"eight_s": 4.0, "ramp_s": 1.0}}),
        lambda: te.TrackEnv("rates", overrides={"mission": {"eight_s": 4.0, "ramp_s": 1.0}}),
        lambda: te.ForestEnv(overrides={"timeout_s": 6.0}),
        lambda: te.ForestEnv(action="primitive", overrides={"timeout_s": 6.0}),
    ],
)
def test_gymnasium_env_checker_passes(make) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its advice on unbounded and unnormalised boxes
        check_env(make(), skip_render_check=True)


def test_reference_policy_reaches_the_goal_of_world1() -> None:
    # world 1 (seed 2) with 60 of its 150 poles: a shorter flight through the same box
    env = gym.make("tubefly/Forest-v0", overrides={"world": {"n_poles": 60}})
    obs, _ = env.reset(seed=2)
    policy = te.reference_policy(env)
    total = 0.0
    while True:
        obs, reward, term, trunc, info = env.step(policy(obs))
        total += reward
        if term or trunc:
            break
    assert term and not trunc
    assert info["status"] == "GOAL_REACHED" and info["failure_cause"] is None
    assert info["min_clearance_m"] > 0.15
    assert total > 100.0  # progress (about 79 m) and the goal bonus
