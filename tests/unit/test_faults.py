"""Issue 14: missions that can fail (defect 3) and faults beyond the budget.

Short hover and track flights (a few simulated seconds each).
"""

from __future__ import annotations

import numpy as np
import pytest

from tubefly.dynamics.disturbance import NoDisturbance
from tubefly.experiments.sweeps.report import is_success
from tubefly.sim.faults import FaultMonitor, GustDisturbance, SlowDownReference
from tubefly.sim.loop import ExitStatus, Flight, fly
from tubefly.sim.mission import make_reference_source
from tubefly.sim.scenario import Faults, Mission, load_scenario

SHORT = {"hold_s": 2.0}

# ------------------------------------------------------------------ defect 3


def test_a_hover_blown_away_ends_tracking_lost_and_is_not_a_success() -> None:
    r = fly(
        load_scenario(
            "hover", mission=SHORT, disturbance={"kind": "constant", "vector_mps2": [0, 50, 0]}
        )
    )
    assert r.status is ExitStatus.TRACKING_LOST
    assert r.summary["failure_cause"] == "tracking_lost"
    err = np.linalg.norm(r.log["truth_position"][-1] - r.log["ref_position"][-1])
    assert err == pytest.approx(1.0, abs=0.05)  # ended at the scenario's 1 m limit
    assert not is_success({"status": r.status.value, "mission": "hover"})


def test_the_tracking_limit_is_the_scenarios() -> None:
    wind = {"kind": "constant", "vector_mps2": [0, 50, 0]}
    tight = fly(
        load_scenario("hover", mission={**SHORT, "tracking_limit_m": 0.3}, disturbance=wind)
    )
    loose = fly(
        load_scenario("hover", mission={**SHORT, "tracking_limit_m": 3.0}, disturbance=wind)
    )
    assert tight.status is loose.status is ExitStatus.TRACKING_LOST
    assert tight.summary["sim_time_s"] < loose.summary["sim_time_s"]


def test_a_track_into_the_ground_ends_in_a_collision() -> None:
    sc = load_scenario(
        "track",
        mission={"peak_speed_mps": 100.0, "eight_s": 6.0, "tracking_limit_m": None},
        bounds={"x_m": [-100, 100], "y_m": [-100, 100]},
    )
    r = fly(sc)
    assert r.status is ExitStatus.COLLISION
    assert r.summary["collision_with"] == "ground" and r.summary["failure_cause"] == "hit_ground"
    assert r.summary["collision_time_s"] == pytest.approx(r.summary["sim_time_s"])


# ------------------------------------------------------------------ the slow-down reference


def test_slowing_down_brakes_smoothly_and_resuming_keeps_the_path() -> None:
    mission = Mission(kind="track", eight_s=20.0)
    inner = make_reference_source(mission, np.zeros(3))
    slow = SlowDownReference(make_reference_source(mission, np.zeros(3)), ramp_s=2.0)
    dt = 0.002
    ts = np.arange(0.0, 20.0, dt)
    refs = []
    for t in ts:
        if abs(t - 7.0) < dt / 2:
            slow.set_rate(t, 0.0)
        if abs(t - 11.0) < dt / 2:
            slow.set_rate(t, 1.0)
        refs.append(slow.reference(t))
    p = np.array([r.position for r in refs])
    v = np.array([r.velocity for r in refs])
    a = np.array([r.acceleration for r in refs])
    # continuous: no jump bigger than the derivative allows
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 6.0 * dt
    assert np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)) < 10.0 * dt
    np.testing.assert_allclose(np.diff(p, axis=0) / dt, 0.5 * (v[1:] + v[:-1]), atol=2e-3)
    np.testing.assert_allclose(np.diff(v, axis=0) / dt, 0.5 * (a[1:] + a[:-1]), atol=5e-2)
    stopped = (ts > 9.0) & (ts < 11.0)
    assert np.max(np.linalg.norm(v[stopped], axis=1)) < 1e-12  # at rest between the ramps
    # the brake lost half a ramp, the stop 2 s, the restart half a ramp: 4 s behind
    assert slow.delay_s(19.0) == pytest.approx(4.0, abs=1e-9)
    np.testing.assert_allclose(slow.reference(19.0).position, inner.reference(15.0).position)
    # never slowed: exactly the inner reference
    fresh = SlowDownReference(inner, 2.0)
    assert fresh.reference(12.3).position.tolist() == inner.reference(12.3).position.tolist()


# ------------------------------------------------------------------ injection and noticing


def test_gusts_add_to_the_disturbance_in_their_window() -> None:
    faults = Faults(gusts=({"t_s": 1.0, "duration_s": 0.5, "vector_mps2": (0.0, 6.0, 0.0)},))
    d = GustDisturbance(NoDisturbance(), faults)
    assert d.sample(0.99, np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    assert d.sample(1.2, np.zeros(3)).tolist() == [0.0, 6.0, 0.0]
    assert d.sample(1.5, np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_array_equal(d.sample_many(np.array([0.5, 1.2]))[:, 1], [0.0, 6.0])


def test_a_rotor_loses_its_thrust_at_its_tick() -> None:
    sc = load_scenario(
        "hover", mission=SHORT, faults={"rotor_losses": [{"rotor": 2, "fraction": 0.3, "t_s": 4.5}]}
    )
    flight = Flight(sc)
    r = flight.run()
    np.testing.assert_allclose(flight.plant.rotor_efficiency, [1.0, 1.0, 0.7, 1.0])
    assert r.summary["faults"] == "rotor_loss" and r.summary["fault_time_s"] == 4.5
    assert r.status is ExitStatus.COMPLETED  # 30 % of one rotor, hovering: survived


def test_an_imu_bias_step_moves_the_true_bias() -> None:
    step = {"t_s": 4.5, "accel_mps2": [0.3, 0.0, 0.0], "gyro_radps": [0.0, 0.0, 0.01]}
    sc = load_scenario("hover", mission=SHORT, faults={"imu_bias_steps": [step]})
    base = Flight(load_scenario("hover", mission=SHORT))
    base.run()
    flight = Flight(sc)
    flight.run()
    np.testing.assert_allclose(flight.imu.accel_bias - base.imu.accel_bias, [0.3, 0, 0])
    np.testing.assert_allclose(flight.imu.gyro_bias - base.imu.gyro_bias, [0, 0, 0.01])


def test_a_pose_dropout_is_noticed_and_the_mission_waits_for_the_pose() -> None:
    sc = load_scenario("hover", mission={"hold_s": 4.0}, faults={"pose_dropouts_s": [[4.5, 5.5]]})
    s = fly(sc).summary
    assert s["status"] == "COMPLETED"
    assert s["alarm_cause"] == "observer" and s["alarms"] == 1
    assert 0.2 < s["alarm_latency_s"] < 0.3  # DEGRADED 0.25 s after the last pose
    assert 1.5 < s["mission_delay_s"] < 2.5 and s["reaction"] == "slow"
    quiet = fly(
        sc.model_copy(update={"monitor": sc.monitor.model_copy(update={"reaction": "none"})})
    )
    assert quiet.summary["alarm_cause"] == "observer" and quiet.summary["mission_delay_s"] is None


def test_a_healthy_flight_raises_no_alarm_and_loses_no_time() -> None:
    for kind in ("casc", "pid"):
        s = fly(load_scenario("hover", mission=SHORT, controller={"kind": kind})).summary
        assert s["alarms"] == 0 and s["mission_delay_s"] == 0.0 and s["faults"] is None


def test_the_monitor_needs_persistence_and_clears_after_a_quiet_while() -> None:
    sc = load_scenario("hover", monitor={"persist_s": 0.05, "clear_s": 0.2})
    m = FaultMonitor(sc, 100.0, None)
    for k in range(4):  # 4 samples outside: below the 5 of persist_s
        m.update(0.01 * k, True, False)
    m.update(0.04, False, False)
    assert not m.active
    for k in range(5, 10):
        m.update(0.01 * k, True, False)
    assert m.active and m.cause == "sliding"
    for k in range(10, 29):
        m.update(0.01 * k, False, False)
    assert m.active  # 0.19 s quiet
    m.update(0.30, False, False)
    assert not m.active and m.count == 1
    m.update(0.31, None, True)
    assert m.active and m.cause == "observer" and m.count == 2
