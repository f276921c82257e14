"""A flight's rerun recording, read back with rerun's own reader; and ``replay``'s answers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rerun")

from tubefly.sim.log import FlightLog
from tubefly.viz.recording import (
    TIMELINE,
    CloudEvent,
    MapEvent,
    PlanEvent,
    quat_wxyz_to_xyzw,
    read_recording,
    record_flight,
    scenario_world,
    write_recording,
)
from tubefly.viz.replay import find_recording, replay
from tubefly.world.forest import World, resolve_world

pytestmark = pytest.mark.integration

FLIGHT_S = 3.0

# Entities written once (static) for a flight through a world, with their instance counts.
STATIC = {
    "/world": 1,
    "/world/bounds": 1,
    "/world/start": 1,
    "/world/goal": 1,
    "/world/paths/truth": 1,
    "/world/paths/reference": 1,
    "/world/paths/estimate": 1,
    "/world/vehicle/body": 2,
    "/world/vehicle/rotors": 4,
    "/summary": 1,
}
# Entities with one sample per log row.
PER_ROW = [
    "/world/vehicle",
    "/world/estimate",
    "/world/reference/point",
    "/world/reference/tube",
    "/world/reference/buffer",
    "/plots/tracking_error/error",
    "/plots/tracking_error/xy_norm",
    "/plots/tracking_error/bound",
    "/plots/sliding/s",
    "/plots/sliding/phi",
    "/plots/obstacles/count",
    "/plots/planner/buffer_m",
    "/plots/planner/plan_latency_ms",
    "/plots/estimates/thrust_gain/estimate",
    "/plots/estimates/thrust_gain/true",
    "/plots/estimates/drag/estimate",
    "/plots/estimates/drag/true",
    "/plots/estimation/position_error",
    "/plots/estimation/velocity_error",
    "/plots/estimation/attitude_error_deg",
    "/plots/throttle",
    "/plots/disturbance",
]
# Log channels drawn by the entities above (every other channel goes to /channels/<name>).
DRAWN = {
    "t",
    "truth_position",
    "truth_quat",
    "est_position",
    "ref_position",
    "casc_bound_m",
    "casc_s_mps",
    "casc_phi_mps",
    "obstacle_count",
    "buffer_m",
    "plan_latency_ms",
    "b_inv_true_throttle_per_mps2",
    "b_inv_hat_throttle_per_mps2",
    "casc_drag_hat_per_m",
    "est_velocity",
    "truth_velocity",
    "est_quat",
    "throttle",
    "disturbance",
}


@pytest.fixture(scope="module")
def flown() -> tuple[FlightLog, World, Any]:
    """A short flight into world 1 (seed 0), cut by the timeout; its world; the scenario."""
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    sc = load_scenario("world1", seed=0, timeout_s=FLIGHT_S)
    result = fly(sc)
    world = scenario_world(sc)
    assert world is not None
    return result.log, world, sc


@pytest.fixture(scope="module")
def flight(flown: tuple[FlightLog, World, Any]) -> tuple[FlightLog, World]:
    return flown[0], flown[1]


def _events(log: FlightLog) -> list[CloudEvent | MapEvent | PlanEvent]:
    """Two of each kind of event, made from the log's positions."""
    t, pos = log["t"], log["truth_position"]
    events: list[CloudEvent | MapEvent | PlanEvent] = []
    for k in (len(t) // 3, 2 * len(t) // 3):
        ahead = pos[k] + np.array([3.0, 0.0, 0.0])
        cloud = ahead + np.random.default_rng(k).normal(scale=0.3, size=(40, 3))
        line = np.linspace(pos[k], ahead, 6)
        events.append(CloudEvent(float(t[k]), cloud))
        events.append(MapEvent(float(t[k]), np.vstack([cloud, cloud + 1.0])))
        events.append(
            PlanEvent(
                float(t[k]),
                candidates_free=[line, line + np.array([0.0, 0.5, 0.0])],
                candidates_blocked=[line + np.array([0.0, -0.5, 0.0])],
                committed=line,
                backup=line[:3],
                emergency_stop=k == 2 * len(t) // 3,
            )
        )
    return events


def _component_rows(path: Path, entity: str, component: str) -> tuple[np.ndarray, list]:
    """(times in ns, values) of one component of one entity, read with rerun's reader."""
    from rerun.chunk import RrdReader

    times: list[int] = []
    values: list = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for fld, col in zip(batch.schema, batch.columns, strict=True):
            meta = {k.decode(): v.decode() for k, v in (fld.metadata or {}).items()}
            if meta.get("rerun:component") == component:
                times += batch.column(TIMELINE).cast("int64").to_pylist()
                values += col.to_pylist()
    order = np.argsort(times)
    return np.asarray(times)[order], [values[i] for i in order]


def test_recording_has_every_entity_with_a_sample_per_log_row(
    flight: tuple[FlightLog, World], tmp_path: Path
) -> None:
    log, world = flight
    n = len(log)
    assert n == pytest.approx(FLIGHT_S * 100, abs=2)  # 100 Hz log
    path = write_recording(
        log,
        world,
        tmp_path / "out" / "flight.rrd",
        events=_events(log),
        truth_drag_per_m=[0.05, 0.05, 0.0],
    )
    assert path.is_file() and path.stat().st_size > 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["flight.rrd"]  # no temporary
    from rerun_bindings import check_for_rrd_footer

    assert check_for_rrd_footer(str(path))  # fully flushed and closed
    info = read_recording(path)

    assert info["/world/poles"].static_instances == world.n_poles == 150
    assert info["/world/poles"].samples == 0
    assert "Cylinders3D:radii" in info["/world/poles"].components
    for entity, count in STATIC.items():
        assert info[entity].static, entity
        assert info[entity].static_instances == count, entity
    for entity in PER_ROW:
        assert info[entity].samples == n, entity
        assert info[entity].timelines == (TIMELINE,), entity
    # every other channel of the log, under /channels/, one sample per row
    others = {e.removeprefix("/channels/") for e in info if e.startswith("/channels/")}
    assert others == set(log.channels) - DRAWN
    assert {"rotor_speed", "truth_omega", "thrust_cmd", "moment_cmd"} <= others
    for name in others:
        assert info[f"/channels/{name}"].samples == n, name
    # the events, at their times
    for entity in (
        "/world/camera/cloud",
        "/world/planner/map",
        "/world/planner/candidates_free",
        "/world/planner/candidates_blocked",
        "/world/planner/committed",
        "/world/planner/backup",
    ):
        assert info[entity].samples == 2, entity
    assert info["/events/emergency_stop"].samples == 1
    assert info["/world/planner/emergency_stop"].samples == 1
    assert info["/events/status"].samples == 1
    # one timeline only: no wall-clock log_time, no log_tick
    assert {tl for e in info.values() for tl in e.timelines} == {TIMELINE}


def test_recording_pose_is_the_logs_with_the_quaternion_scalar_last(
    flight: tuple[FlightLog, World], tmp_path: Path
) -> None:
    log, world = flight
    path = write_recording(log, world, tmp_path / "flight.rrd")
    times, quats = _component_rows(path, "/world/vehicle", "Transform3D:quaternion")
    _, translations = _component_rows(path, "/world/vehicle", "Transform3D:translation")
    t = log["t"]
    np.testing.assert_allclose(times, np.round(t * 1e9), atol=1)  # simulated seconds, as ns
    q_log = log["truth_quat"]
    q_rec = np.array([q[0] for q in quats])
    np.testing.assert_allclose(q_rec, quat_wxyz_to_xyzw(q_log), atol=1e-6)
    assert np.abs(q_log[:, 1:]).max() > 1e-3  # the vehicle did rotate: the check has teeth
    np.testing.assert_allclose(
        np.array([p[0] for p in translations]), log["truth_position"], atol=1e-4
    )
    # the tube is a box of half-size bound around the reference
    _, half = _component_rows(path, "/world/reference/tube", "Boxes3D:half_sizes")
    np.testing.assert_allclose(np.array([h[0] for h in half]), log["casc_bound_m"], atol=1e-6)


def test_record_flight_writes_dir_flight_rrd_with_the_scenarios_world(
    flown: tuple[FlightLog, World, Any], tmp_path: Path
) -> None:
    log, _, sc = flown
    path = record_flight(log, sc, tmp_path)
    assert path == tmp_path / "flight.rrd" and find_recording(tmp_path) == path
    info = read_recording(path)
    # the loop's world: world 1 regenerated from the scenario's seed, as resolve_world does
    assert info["/world/poles"].static_instances == resolve_world("world1", 0).n_poles
    # the true drag of the scenario's vehicle, beside CASC's estimate
    assert info["/plots/estimates/drag/true"].samples == len(log)
    _, drag = _component_rows(path, "/plots/estimates/drag/true", "Scalars:scalars")
    np.testing.assert_allclose(drag[0], sc.truth_vehicle().drag)


def test_quat_conversion() -> None:
    np.testing.assert_array_equal(quat_wxyz_to_xyzw([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])
    q = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(quat_wxyz_to_xyzw(q), [[0, 0, 0, 1], [1, 0, 0, 0]])


def test_recording_skips_channels_missing_from_the_log(
    flight: tuple[FlightLog, World], tmp_path: Path
) -> None:
    log, _ = flight
    keep = {"t", "truth_position", "truth_quat", "ref_position", "throttle"}
    short = FlightLog(
        {k: v for k, v in log.channels.items() if k in keep},
        {k: v for k, v in log.data.items() if k in keep},
        {"status": "TIMEOUT"},
    )
    path = write_recording(short, None, tmp_path / "flight.rrd")
    info = read_recording(path)
    assert info["/world/vehicle"].samples == len(log)
    assert info["/plots/tracking_error/error"].samples == len(log)
    assert info["/plots/throttle"].samples == len(log)
    for absent in (
        "/world/poles",
        "/world/reference/tube",
        "/world/reference/buffer",
        "/plots/sliding/s",
        "/world/estimate",
    ):
        assert absent not in info
    assert not any(e.startswith("/channels/") for e in info)


def test_recording_refuses_a_log_without_time(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'t'"):
        write_recording(FlightLog(), None, tmp_path / "x.rrd")


def test_replay_answers_without_a_display_or_a_recording(
    flight: tuple[FlightLog, World], tmp_path: Path
) -> None:
    log, world = flight
    rec = write_recording(log, world, tmp_path / "flight.rrd")
    assert find_recording(tmp_path) == rec
    lines: list[str] = []
    ran: list[list[str]] = []

    def fake_run(cmd: list[str]) -> int:
        ran.append(list(cmd))
        return 0

    # no display, native viewer: one line, exit 2, nothing started
    assert replay(tmp_path, False, echo=lines.append, run=fake_run, environ={}) == 2
    assert len(lines) == 1 and "no display" in lines[0] and "--web" in lines[0]
    assert str(rec) in lines[0] and ran == []
    # no recording in the folder
    lines.clear()
    assert replay(tmp_path / "empty", False, echo=lines.append, run=fake_run) == 2
    assert "no flight.rrd" in lines[0] and ran == []
    # with a display: the native viewer on the file
    assert replay(tmp_path, False, echo=lines.append, run=fake_run, environ={"DISPLAY": ":0"}) == 0
    assert ran[-1][-1] == str(rec) and "--web-viewer" not in ran[-1]
    # --web works without a display, serving on localhost
    lines.clear()
    assert replay(tmp_path, True, echo=lines.append, run=fake_run, environ={}, web_port=9999) == 0
    assert "--web-viewer" in ran[-1] and "9999" in ran[-1] and "127.0.0.1" in ran[-1]
    assert "http://localhost:9999/" in lines[0]
    assert Path(ran[-1][0]).name.startswith("rerun")


def test_a_recorded_flight_carries_its_clouds_plans_and_map() -> None:
    """``fly(..., record_every=N)`` collects the events a recording draws: one cloud and
    one planning cycle every N-th depth frame, the map now and then."""
    from tubefly.sim.events import CloudEvent, MapEvent, PlanEvent
    from tubefly.sim.loop import fly
    from tubefly.sim.scenario import load_scenario

    sc = load_scenario("world1", seed=0, timeout_s=4.0)
    result = fly(sc, record_every=4)
    clouds = [e for e in result.events if isinstance(e, CloudEvent)]
    plans = [e for e in result.events if isinstance(e, PlanEvent)]
    maps = [e for e in result.events if isinstance(e, MapEvent)]
    frames = int(4.0 * sc.rates.camera_hz)
    assert abs(len(clouds) - frames / 4) <= 1 and len(plans) == len(clouds)
    assert 1 <= len(maps) <= len(clouds)
    cruising = [p for p in plans if p.committed is not None]
    assert cruising and all(p.backup is not None for p in cruising)
    # the backup starts where the committed primitive ends (the branch point)
    for p in cruising:
        np.testing.assert_allclose(p.committed[-1], p.backup[0], atol=1e-9)
    assert any(len(p.candidates_free) for p in plans)
