"""The Gymnasium environments: spaces, seeding, the episode's end, bad arguments, vectors."""

import gymnasium as gym
import numpy as np
import pytest

import tubefly.envs as te
from tubefly.errors import ConfigError
from tubefly.sim.loop import ExitStatus, Flight, fly
from tubefly.sim.scenario import load_scenario

SHORT_TRACK = {"mission": {"eight_s": 4.0, "ramp_s": 1.0}}


def rollout(env: gym.Env, seed: int, n: int) -> tuple[list, list]:
    """Observations and rewards of n seeded random steps."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    observations, rewards = [obs], []
    for _ in range(n):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        observations.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return observations, rewards


def test_flight_in_steps_is_the_flight_in_one_go() -> None:
    sc = load_scenario("hover", mission={"hold_s": 1.0})
    whole = fly(sc).summary
    flight = Flight(sc)
    flight.start()
    k = 0
    while flight.advance(k):
        assert flight.tick == k and flight.estimate is not None
        k += 10
    stepped = flight.finish().summary
    wall = {"wall_time_s", "realtime_factor"}
    assert {k: v for k, v in stepped.items() if k not in wall} == {
        k: v for k, v in whole.items() if k not in wall
    }
    with pytest.raises(ValueError, match="until_tick"):
        f = Flight(sc)
        f.start()
        f.advance(3)  # not a control tick (every 2)


def test_both_environments_are_registered() -> None:
    for env_id in te.ENV_IDS:
        assert env_id in gym.registry


def test_track_seeded_rollout_is_identical_twice() -> None:
    env = te.TrackEnv(overrides=SHORT_TRACK, wind="gusts")
    a_obs, a_rew = rollout(env, 3, 40)
    b_obs, b_rew = rollout(env, 3, 40)
    np.testing.assert_array_equal(np.stack(a_obs), np.stack(b_obs))
    assert a_rew == b_rew
    c_obs, _ = rollout(env, 4, 40)
    assert not np.array_equal(np.stack(a_obs[1:]), np.stack(c_obs[1 : len(a_obs)]))


def test_track_random_policy_loses_the_track_and_is_terminated() -> None:
    env = te.TrackEnv(overrides=SHORT_TRACK)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(2000):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        if term or trunc:
            break
    assert term and not trunc
    assert info["status"] in (ExitStatus.TRACKING_LOST, ExitStatus.COLLISION)
    assert info["failure_cause"] is not None and "rms_xy_error_m" in info
    assert reward < -1.0  # the seconds left, at the tracking limit
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32


def test_track_reference_policy_completes_the_mission_truncated() -> None:
    env = gym.make("tubefly/Track-v0", overrides=SHORT_TRACK)
    obs, _ = env.reset(seed=1)
    policy = te.reference_policy(env)
    total = 0.0
    while True:
        obs, reward, term, trunc, info = env.step(policy(obs))
        total += reward
        if term or trunc:
            break
    assert trunc and not term and info["status"] == "COMPLETED"
    assert info["peak_xy_error_m"] < 0.1
    assert -0.5 < total < 0.0


def test_track_rates_action_hovers_with_the_reference_policy() -> None:
    env = te.TrackEnv("rates", overrides={"mission": {"eight_s": 2.0, "ramp_s": 1.0}})
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (4,)
    policy = te.reference_policy(env)
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            break
    assert trunc and info["status"] == "COMPLETED"
    assert info["peak_z_error_m"] < 0.25


def test_forest_observation_is_the_flight_software_view() -> None:
    env = te.ForestEnv(overrides={"timeout_s": 5.0})
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["depth"].shape == (24, 32) and obs["depth"].dtype == np.float32
    assert info["t_s"] >= 3.0  # after R-TIP's take-off
    flight = env.flight
    assert flight is not None
    # the estimate, not the truth: they differ by the observer's error
    est_p = obs["state"][:3].astype(float)
    assert not np.array_equal(est_p, flight.plant.x[:3].astype(np.float32))
    assert np.linalg.norm(est_p - flight.plant.x[:3]) < 0.2
    np.testing.assert_allclose(obs["goal"], env._goal - est_p, atol=1e-4)
    assert obs["buffer"][0] > 0.15  # radius + tube
    assert np.all(obs["bound"] > 0.0)  # CASC's tube


def test_forest_hovering_agent_is_truncated_at_the_timeout() -> None:
    env = te.ForestEnv(overrides={"timeout_s": 5.0}, yaw="motion")
    env.reset(seed=0)
    assert env.action_space.shape == (3,)
    while True:
        _, _, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        if term or trunc:
            break
    assert trunc and not term and info["status"] == "TIMEOUT"
    assert info["failure_cause"] == "stuck"


def test_forest_seeded_rollout_is_identical_twice() -> None:
    env = te.ForestEnv(overrides={"timeout_s": 4.0}, action="primitive")
    a_obs, a_rew = rollout(env, 5, 20)
    b_obs, b_rew = rollout(env, 5, 20)
    assert a_rew == b_rew
    for a, b in zip(a_obs, b_obs, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize(
    "make,field",
    [
        (lambda: te.TrackEnv("thrust"), "action"),
        (lambda: te.TrackEnv(wind="hurricane"), "wind"),
        (lambda: te.TrackEnv(mismatch="mild"), "mismatch"),
        (lambda: te.TrackEnv(action_hz=300.0), "action_hz"),
        (lambda: te.TrackEnv(horizons_s=(-1.0,)), "horizons_s"),
        (lambda: te.TrackEnv(scenario="world1"), "scenario"),
        (lambda: te.ForestEnv("world9"), "world"),
        (lambda: te.ForestEnv(action="jump"), "action"),
        (lambda: te.ForestEnv(yaw="spin"), "yaw"),
        (lambda: te.ForestEnv(action="primitive", yaw="agent"), "yaw"),
        (lambda: te.ForestEnv(depth_shape=(5, 32)), "depth_shape"),
        (lambda: te.ForestEnv(collision_penalty=-1.0), "collision_penalty"),
        (lambda: te.ForestEnv(overrides={"timeout_s": -1.0}), "timeout_s"),
    ],
)
def test_bad_arguments_are_refused_in_one_line_naming_the_field(make, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        make()
    message = str(err.value)
    assert field in message and "\n" not in message


def test_reference_policy_refuses_other_environments() -> None:
    with pytest.raises(ConfigError, match="env:"):
        te.reference_policy(gym.make("CartPole-v1"))


def test_vectorised_track_steps_several_flights_per_call() -> None:
    envs = gym.vector.SyncVectorEnv([lambda: te.TrackEnv(overrides=SHORT_TRACK) for _ in range(2)])
    obs, _ = envs.reset(seed=[0, 1])
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    for _ in range(5):
        obs, rewards, term, trunc, _ = envs.step(np.zeros((2, 3), dtype=np.float32))
    assert rewards.shape == (2,) and not term.any() and not trunc.any()
    assert not np.array_equal(obs[0], obs[1])  # two seeds, two noise streams
    envs.close()
    made = gym.make_vec(
        "tubefly/Track-v0", num_envs=2, vectorization_mode="sync", overrides=SHORT_TRACK
    )
    obs, _ = made.reset(seed=7)
    assert obs.shape[0] == 2
    made.step(np.zeros((2, 3), dtype=np.float32))
    made.close()
