"""Issue 14's fuzz suite: inputs cannot crash, and meaningless ones are refused.

Two parts:

- A corpus of malformed files (``fuzz_corpus/``, listed with the field each must name in
  ``fuzz_corpus/expected.json``), each given to the ``tubefly`` command it belongs to
  (``fly``, ``world``, ``sweep``; vehicles through a scenario that names them).
- Property-based generation (hypothesis, derandomised so every run sees the same
  inputs): scenario, vehicle, world and sweep tables, mostly near-valid with some values
  replaced by junk (NaN, infinities, huge and tiny numbers, negative values, wrong
  types, long strings, nesting), and bad scenario files through the command line.

For every input: either a one-line :class:`ConfigError` naming the field (from the
command: exit code 2, one line on stderr, no traceback, nothing written), or, when it
is accepted, it passes the meaningfulness oracle (:func:`meaningful_flight`). Each input
must be decided within :data:`LIMIT_S` (an alarm interrupts a hang).
"""

from __future__ import annotations

import json
import math
import signal
import string
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tubefly.cli import main
from tubefly.errors import ConfigError
from tubefly.experiments.sweeps.spec import build_tasks, parse_spec
from tubefly.params import load_vehicle
from tubefly.sim.scenario import MissionKind, load_inputs
from tubefly.world.forest import load_world

CORPUS = Path(__file__).parent / "fuzz_corpus"
SHIPPED_VEHICLE = Path(__file__).parents[2] / "vehicles" / "paper_quad.toml"
LIMIT_S = 5.0
"""Longest time one input may take to be accepted or refused."""

FUZZ = settings(
    derandomize=True,
    deadline=None,  # the alarm bounds time instead (a deadline only reports afterwards)
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    database=None,
)


class HangError(Exception):
    """An input took longer than LIMIT_S."""


@contextmanager
def bounded(seconds: float = LIMIT_S) -> Iterator[None]:
    """Interrupt the block with :class:`HangError` after ``seconds``."""

    def on_alarm(signum: int, frame: Any) -> None:
        raise HangError(f"no decision within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def one_line(err: ConfigError) -> str:
    msg = str(err)
    assert msg and "\n" not in msg, repr(msg)
    field, sep, reason = msg.partition(": ")
    assert sep and field and reason, f"no field named: {msg!r}"
    return msg


# ------------------------------------------------------------------ TOML writing


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, RawToml):
        return v.text
    raise TypeError(type(v))


class RawToml:
    """A TOML value written as is (dates, which Python cannot write as JSON)."""

    def __init__(self, text: str) -> None:
        self.text = text


def to_toml(table: dict[str, Any]) -> str:
    """TOML text: top-level values first, then one [table] per sub-table (None: left out)."""
    top = {k: v for k, v in table.items() if v is not None and not isinstance(v, dict)}
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in top.items()]
    for k, v in table.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [
                f"{json.dumps(kk)} = {toml_value(vv)}" for kk, vv in v.items() if vv is not None
            ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ strategies

JUNK_FLOATS = st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, -1e-300, 0.0, -1.0, 1e12, 1e13]
)
JUNK = st.one_of(
    JUNK_FLOATS,
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.booleans(),
    st.text(alphabet=string.printable, max_size=30),
    st.just("x" * 5000),
    st.just(RawToml("1979-05-27T07:32:00Z")),
    st.lists(st.floats(allow_nan=True), max_size=5),
    st.recursive(st.integers(0, 3), lambda c: st.lists(c, max_size=2), max_leaves=8),
    st.dictionaries(st.sampled_from(["a", "kind", "x_m"]), st.integers(), max_size=2),
)

SCENARIO_FIELDS: dict[str, list[str]] = {
    "": ["seed", "timeout_s", "perfect_state", "name", "vehicle"],
    "mission": [
        "kind",
        "altitude_m",
        "wait_s",
        "climb_s",
        "hold_s",
        "yaw_rad",
        "settle_s",
        "eight_s",
        "ramp_s",
        "eight_amplitude_m",
        "peak_speed_mps",
        "tracking_limit_m",
    ],
    "rates": ["physics_hz", "imu_hz", "control_hz", "pose_hz", "camera_hz", "log_hz"],
    "initial": ["position_m", "yaw_rad"],
    "bounds": ["x_m", "y_m", "z_max_m"],
    "mismatch": ["thrust_gain_ratio", "drag_known", "inertia_ratio"],
    "disturbance": ["kind", "amplitude_mps2", "period_s", "vector_mps2", "start_s", "axis"],
    "faults": ["pose_dropouts_s", "pose_outliers", "rotor_losses", "gusts", "imu_bias_steps"],
    "monitor": ["reaction", "persist_s", "clear_s", "stop_s"],
    "controller": ["kind"],
}
FIELD_PATHS = [(table, key) for table, keys in SCENARIO_FIELDS.items() for key in keys]

_pos = st.floats(0.05, 20.0)
NEAR_VALID: dict[str, Any] = {
    "seed": st.integers(0, 2**40),
    "timeout_s": st.one_of(st.none(), st.floats(0.5, 30.0)),
    "perfect_state": st.booleans(),
    "name": st.text(string.ascii_letters, max_size=20),
    "vehicle": st.sampled_from(["paper_quad", "missing.toml", "paper_quad"]),
    "kind": st.sampled_from(["hover", "track", "none", "sine", "constant", "casc", "pid"]),
    "altitude_m": st.floats(0.1, 50.0),
    "hold_s": st.floats(0.0, 3.0),
    "wait_s": st.floats(0.0, 2.0),
    "climb_s": st.floats(0.5, 4.0),
    "yaw_rad": st.floats(-7.0, 7.0),
    "settle_s": st.floats(0.0, 2.0),
    "eight_s": st.floats(1.0, 6.0),
    "ramp_s": st.floats(0.5, 3.0),
    "eight_amplitude_m": st.lists(st.floats(0.5, 60.0), min_size=2, max_size=2),
    "peak_speed_mps": st.floats(0.1, 120.0),
    "tracking_limit_m": st.one_of(st.none(), st.floats(0.01, 10.0)),
    "physics_hz": st.sampled_from([500.0, 1000.0, 2000.0, 999.0]),
    "imu_hz": st.sampled_from([250.0, 500.0, 1000.0]),
    "control_hz": st.sampled_from([250.0, 500.0, 300.0]),
    "pose_hz": st.sampled_from([31.25, 30.0, 62.5, 1000.0, 2000.0]),
    "camera_hz": st.sampled_from([62.5, 50.0, 60.0]),
    "log_hz": st.sampled_from([100.0, 50.0, 1000.0, 7.0]),
    "position_m": st.lists(st.floats(-60.0, 60.0), min_size=3, max_size=3),
    "z_max_m": st.floats(0.5, 40.0),
    "x_m": st.lists(st.floats(-300.0, 300.0), min_size=2, max_size=2),
    "y_m": st.lists(st.floats(-100.0, 100.0), min_size=2, max_size=2),
    "thrust_gain_ratio": st.floats(0.05, 4.0),
    "drag_known": st.booleans(),
    "inertia_ratio": st.floats(0.05, 12.0),
    "amplitude_mps2": st.floats(0.0, 150.0),
    "period_s": st.floats(0.001, 20.0),
    "vector_mps2": st.lists(st.floats(-150.0, 150.0), min_size=3, max_size=3),
    "axis": st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    "start_s": st.floats(0.0, 10.0),
    "reaction": st.sampled_from(["slow", "none", "panic"]),
    "persist_s": _pos,
    "clear_s": _pos,
    "stop_s": _pos,
    "pose_outliers": st.lists(
        st.fixed_dictionaries(
            {
                "t_s": st.floats(0.0, 30.0),
                "offset_m": st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
            }
        ),
        max_size=2,
    ),
    "imu_bias_steps": st.lists(
        st.fixed_dictionaries(
            {
                "t_s": st.floats(0.0, 30.0),
                "accel_mps2": st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3),
            }
        ),
        max_size=2,
    ),
    "rotor_losses": st.lists(
        st.fixed_dictionaries(
            {"rotor": st.integers(-1, 4), "fraction": st.floats(0.0, 1.0), "t_s": st.floats(0, 30)}
        ),
        max_size=2,
    ),
    "gusts": st.lists(
        st.fixed_dictionaries(
            {
                "t_s": st.floats(-1.0, 30.0),
                "duration_s": st.floats(0.0, 5.0),
                "vector_mps2": st.lists(st.floats(-150, 150), min_size=3, max_size=3),
            }
        ),
        max_size=2,
    ),
    "pose_dropouts_s": st.lists(
        st.lists(st.floats(-1.0, 30.0), min_size=2, max_size=2), max_size=2
    ),
}


def value_for(key: str, near: dict[str, Any]) -> Any:
    """Mostly near-valid values of the field (two in three), else junk."""
    if key in near:
        return st.one_of(near[key], near[key], JUNK)
    return JUNK


@st.composite
def scenario_tables(draw: st.DrawFn) -> dict[str, Any]:
    """A hover or track scenario table with one to four values replaced."""
    kind = draw(st.sampled_from(["hover", "track"]))
    table: dict[str, Any] = {
        "mission": {"kind": kind, "hold_s": 1.0, "eight_s": 4.0},
        "disturbance": {"kind": draw(st.sampled_from(["none", "sine", "constant"]))},
    }
    for table_name, key in draw(st.lists(st.sampled_from(FIELD_PATHS), min_size=1, max_size=4)):
        value = draw(value_for(key, NEAR_VALID))
        if table_name:
            table.setdefault(table_name, {})[key] = value
        else:
            table[key] = value
    return table


VEHICLE_KEYS = [
    ("body", "mass_kg"),
    ("body", "radius_m"),
    ("body", "inertia_kgm2"),
    ("rotors", "arm_length_m"),
    ("rotors", "thrust_coefficient_N_per_radps2"),
    ("rotors", "yaw_torque_coefficient_m"),
    ("rotors", "rotor_speed_max_radps"),
    ("rotors", "idle_fraction"),
    ("rotors", "esc_time_constant_s"),
    ("aero", "drag_coefficient_per_m"),
    ("imu", "accel_noise_density_mps2_per_rthz"),
    ("imu", "gyro_bias_initial_std_radps"),
    ("pose_sensor", "latency_s"),
    ("pose_sensor", "attitude_noise_std_deg"),
]
VEHICLE_NEAR = {
    "mass_kg": st.floats(1e-4, 3.0),
    "radius_m": st.floats(0.0, 12.0),
    "inertia_kgm2": st.one_of(
        st.lists(st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3), min_size=3, max_size=3),
        st.lists(st.floats(0.001, 0.02), min_size=3, max_size=3).map(
            lambda d: [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]
        ),
    ),
    "arm_length_m": st.floats(0.01, 12.0),
    "thrust_coefficient_N_per_radps2": st.floats(1e-7, 1e-5),
    "yaw_torque_coefficient_m": st.floats(0.0, 0.1),
    "rotor_speed_max_radps": st.floats(100.0, 5000.0),
    "idle_fraction": st.floats(0.0, 1.0),
    "esc_time_constant_s": st.floats(1e-5, 0.1),
    "drag_coefficient_per_m": st.lists(st.floats(0.0, 12.0), min_size=3, max_size=3),
    "accel_noise_density_mps2_per_rthz": st.floats(0.0, 2.0),
    "gyro_bias_initial_std_radps": st.floats(0.0, 2.0),
    "latency_s": st.floats(0.0, 1.0),
    "attitude_noise_std_deg": st.floats(0.0, 40.0),
}


def vehicle_table() -> dict[str, Any]:
    import tomllib

    return tomllib.loads(SHIPPED_VEHICLE.read_text())


@st.composite
def vehicle_tables(draw: st.DrawFn) -> dict[str, Any]:
    table = vehicle_table()
    for group, key in draw(st.lists(st.sampled_from(VEHICLE_KEYS), min_size=1, max_size=3)):
        table[group][key] = draw(value_for(key, VEHICLE_NEAR))
    return table


@st.composite
def world_tables(draw: st.DrawFn) -> dict[str, Any]:
    coord = st.one_of(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), JUNK_FLOATS)
    point = st.lists(coord, min_size=3, max_size=3)

    def mostly(default: Any, other: Any) -> Any:
        return draw(st.one_of(st.just(default), st.just(default), other))

    pole = st.fixed_dictionaries(
        {"x_m": st.floats(-30.0, 30.0), "y_m": st.floats(-10.0, 10.0)},
        optional={"radius_m": st.one_of(st.floats(-1.0, 3.0), JUNK_FLOATS)},
    )
    table = {
        "name": draw(st.text(string.ascii_letters, min_size=1, max_size=10)),
        "start": mostly([0.0, 0.0, 0.0], point),
        "goal": mostly([20.0, 0.0, 1.5], point),
        "poles": draw(st.lists(pole, max_size=6)),
        "bounds": {
            "x_min_m": mostly(-5.0, coord),
            "x_max_m": mostly(25.0, coord),
            "y_min_m": -10.0,
            "y_max_m": mostly(10.0, coord),
            "z_max_m": mostly(5.0, coord),
        },
    }
    if draw(st.integers(0, 3)) == 0:
        table["seed"] = draw(st.one_of(st.integers(0, 100), JUNK))
    return table


@st.composite
def sweep_tables(draw: st.DrawFn) -> dict[str, Any]:
    axis_values = {
        "controller": st.lists(
            st.sampled_from(["casc", "pid", "pid-matched", "lqr", ""]), max_size=2
        ),
        "wind": st.lists(
            st.sampled_from(["sine", "steps", "gusts", "none", "tornado"]), max_size=2
        ),
        "wind_amplitude_mps2": st.one_of(
            st.lists(st.one_of(st.floats(-5.0, 150.0), JUNK_FLOATS), max_size=2),
            st.fixed_dictionaries(
                {"start": st.floats(0, 5), "stop": st.floats(0, 5), "num": st.integers(-1, 2)}
            ),
        ),
        "seeds": st.one_of(
            st.lists(st.one_of(st.integers(-2, 5), JUNK_FLOATS), max_size=2),
            st.fixed_dictionaries({"start": st.integers(-1, 3), "count": st.integers(-1, 2)}),
        ),
        "fault": st.lists(st.sampled_from(["none", "gust", "pose_dropout", "meteor"]), max_size=2),
        "speed_mps": st.lists(st.floats(1.0, 8.0), max_size=2),
        "bogus": st.lists(st.integers(), max_size=1),
    }
    axes = {
        name: draw(strategy)
        for name, strategy in axis_values.items()
        if draw(st.integers(0, 3)) == 0
    }
    table: dict[str, Any] = {
        "base": draw(st.sampled_from(["hover", "track", "hover", "nowhere", "", "x/y.toml"])),
        "axes": axes,
    }
    if draw(st.booleans()):
        overrides = draw(scenario_tables())
        overrides.pop("mission", None)
        table["overrides"] = {"mission": {"hold_s": 1.0, "eight_s": 4.0}, **overrides}
    return table


# ------------------------------------------------------------------ the oracle


def meaningful_flight(inputs: Any) -> None:
    """An accepted flight must be one that can be flown and means something."""
    sc = inputs.scenario
    truth = inputs.truth_vehicle()
    nominal = sc.nominal_vehicle(truth)
    dump = json.dumps(sc.model_dump(mode="json"))
    assert "NaN" not in dump and "Infinity" not in dump
    assert 0 < sc.duration_s <= 3600
    rates = sc.rates
    for name in ("imu_hz", "control_hz", "pose_hz", "camera_hz", "log_hz"):
        ratio = rates.physics_hz / getattr(rates, name)
        assert abs(ratio - round(ratio)) < 1e-6 and ratio >= 1
    for J in (truth.inertia, nominal.inertia):
        m = np.linalg.eigvalsh(J)
        assert np.allclose(J, J.T) and m.min() > 0 and m.max() <= m.min() + m[1] + 1e-12
    assert 0 < truth.hover_throttle < 1 and 0 < nominal.hover_throttle < 1
    assert truth.rotors.esc_time_constant_s >= 1 / rates.physics_hz
    assert 0 < truth.body.radius_m <= 10 and 0 < truth.body.mass_kg <= 1000
    if sc.mission.kind is not MissionKind.WORLD and sc.world is None:
        start = np.array(sc.initial.position_m)
        b = sc.bounds
        assert b.x_m[0] < start[0] < b.x_m[1] and b.y_m[0] < start[1] < b.y_m[1]
        assert 0 <= start[2] and start[2] + sc.mission.altitude_m < b.z_max_m
    for kind, t in sc.faults.start_times():
        assert 0 <= t < sc.duration_s, kind
    for loss in sc.faults.rotor_losses:
        assert 0 <= loss.rotor <= 3 and 0 < loss.fraction < 1


def meaningful_vehicle(v: Any) -> None:
    m = np.linalg.eigvalsh(v.inertia)
    assert m.min() > 0 and m.max() <= m.min() + m[1] + 1e-12
    assert 0 < v.hover_throttle < 1
    dump = json.dumps(v.model_dump(mode="json"))
    assert "NaN" not in dump and "Infinity" not in dump


def meaningful_world(w: Any) -> None:
    assert np.all(w.bounds_max > w.bounds_min)
    for p in (w.start, w.goal):
        assert np.all(np.isfinite(p)) and np.all(p >= w.bounds_min) and np.all(p <= w.bounds_max)
        assert p[2] >= 0 and w.poles_containing(p).size == 0
    assert not np.array_equal(w.start, w.goal)
    assert np.all(np.isfinite(w.poles)) and np.all(w.poles[:, 2:] > 0)


def decide(fn: Any, oracle: Any) -> bool:
    """Run one input: True if accepted (and meaningful), False if refused in one line."""
    with bounded():
        try:
            result = fn()
        except ConfigError as err:
            one_line(err)
            return False
    oracle(result)
    return True


def listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


# ------------------------------------------------------------------ generated inputs


@settings(FUZZ, max_examples=300)
@given(table=scenario_tables())
def test_generated_scenarios_are_refused_in_one_line_or_meaningful(
    tmp_path_factory: pytest.TempPathFactory, table: dict[str, Any]
) -> None:
    folder = tmp_path_factory.mktemp("sc")
    path = folder / "sc.toml"
    path.write_text(to_toml(table))
    before = listing(folder)
    decide(lambda: load_inputs(str(path)), meaningful_flight)
    assert listing(folder) == before  # loading writes nothing


@settings(FUZZ, max_examples=200)
@given(table=vehicle_tables())
def test_generated_vehicles_are_refused_in_one_line_or_meaningful(
    tmp_path_factory: pytest.TempPathFactory, table: dict[str, Any]
) -> None:
    folder = tmp_path_factory.mktemp("veh")
    path = folder / "veh.toml"
    path.write_text(to_toml(table))
    decide(lambda: load_vehicle(str(path)), meaningful_vehicle)


@settings(FUZZ, max_examples=200)
@given(table=world_tables(), as_json=st.booleans())
def test_generated_worlds_are_refused_in_one_line_or_meaningful(
    tmp_path_factory: pytest.TempPathFactory, table: dict[str, Any], as_json: bool
) -> None:
    folder = tmp_path_factory.mktemp("world")
    if as_json:
        path = folder / "w.json"
        path.write_text(json.dumps(table, default=lambda o: "1979-05-27"))
    else:
        path = folder / "w.toml"
        path.write_text(to_toml(table))
    decide(lambda: load_world(path), meaningful_world)


@settings(FUZZ, max_examples=150)
@given(table=sweep_tables())
def test_generated_sweeps_are_refused_in_one_line_or_every_flight_is_meaningful(
    tmp_path_factory: pytest.TempPathFactory, table: dict[str, Any]
) -> None:
    folder = tmp_path_factory.mktemp("sweep")

    def build() -> list[Any]:
        return build_tasks(parse_spec(table, root=folder))

    def oracle(tasks: list[Any]) -> None:
        assert tasks and len({t.key for t in tasks}) == len(tasks)
        for task in tasks:
            meaningful_flight(task.inputs)

    decide(build, oracle)


BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e300, -1e300, "2", [1.0], {"a": 1}]
NUMERIC_FIELDS = [
    ("mission", "altitude_m"),
    ("mission", "hold_s"),
    ("mission", "climb_s"),
    ("mission", "peak_speed_mps"),
    ("rates", "physics_hz"),
    ("rates", "log_hz"),
    ("bounds", "z_max_m"),
    ("mismatch", "inertia_ratio"),
    ("mismatch", "thrust_gain_ratio"),
    ("monitor", "persist_s"),
    ("initial", "yaw_rad"),
    ("", "timeout_s"),
]


@settings(FUZZ, max_examples=100)
@given(
    field=st.sampled_from(NUMERIC_FIELDS),
    value=st.sampled_from(BAD_NUMBERS),
    kind=st.sampled_from(["hover", "track"]),
)
def test_bad_scenario_files_on_the_command_line_exit_2_in_one_line(
    tmp_path_factory: pytest.TempPathFactory, field: tuple[str, str], value: Any, kind: str
) -> None:
    folder = tmp_path_factory.mktemp("cli")
    table: dict[str, Any] = {"mission": {"kind": kind}}
    group, key = field
    (table.setdefault(group, {}) if group else table)[key] = value
    path = folder / "bad.toml"
    path.write_text(to_toml(table))
    out = folder / "out"
    with bounded():
        res = CliRunner().invoke(main, ["fly", str(path), "--json", "--out", str(out)])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and key in lines[0], res.stderr
    assert res.stdout == "" and not out.exists()


# ------------------------------------------------------------------ the corpus

CASES = json.loads((CORPUS / "expected.json").read_text())


@pytest.mark.parametrize("case", CASES, ids=[c["file"] for c in CASES])
def test_the_corpus_of_malformed_files_is_refused_in_one_line(
    tmp_path: Path, case: dict[str, str]
) -> None:
    path = CORPUS / case["file"]
    out = tmp_path / "out"
    command = case["command"]
    if command == "fly":
        args = ["fly", str(path), "--json", "--out", str(out)]
    elif command == "vehicle":
        scenario = tmp_path / "sc.toml"
        scenario.write_text(f"vehicle = {json.dumps(str(path))}\n[mission]\nhold_s = 1.0\n")
        args = ["fly", str(scenario), "--json", "--out", str(out)]
    elif command == "world":
        args = ["world", str(path), "--json", "--out", str(out)]
    else:
        args = ["sweep", str(path), "--out", str(out), "--quiet"]
    with bounded():
        res = CliRunner().invoke(main, args)
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert case["named"] in lines[0], lines[0]
    assert "Traceback" not in res.output and res.stdout == ""
    assert not out.exists()
