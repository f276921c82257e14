"""A flight as a rerun recording (``flight.rrd``): the world, the vehicle, the tube, the plots.

:func:`write_recording` turns a :class:`~tubefly.sim.log.FlightLog` (and the
:class:`~tubefly.world.forest.World` it flew in, if any) into one ``.rrd`` file that
rerun's viewer opens (``rerun flight.rrd``, or ``tubefly replay DIR``). It is written
headless: a file sink, no viewer is spawned, nothing is sent over the network.

Everything that changes is on **one timeline**, ``sim_time``, in simulated seconds (the
log's ``t`` column; rerun's "duration" timeline kind). The wall-clock ``log_time`` and the
``log_tick`` timelines that rerun adds by default are switched off.

Entities (each written only when the channels it needs are in the log; a channel absent
from the log, or all NaN, is skipped):

============================  =====================================================
``world``                     static: view coordinates (right-handed, z up)
``world/poles``               static: the poles as cylinders (Cylinders3D)
``world/bounds``              static: the world box (Boxes3D, wireframe)
``world/sections``            static: the reporting sections (Boxes3D on the ground)
``world/start``, ``/goal``    static: start and goal points (Points3D, labelled)
``world/paths/truth``         static: the true path (LineStrips3D); also
                              ``/reference`` and ``/estimate``
``world/vehicle``             the true pose over time (Transform3D); its child
                              ``world/vehicle/body`` (static) draws the X frame
``world/estimate``            the estimated position over time (Points3D)
``world/reference/point``     the reference position over time (Points3D)
``world/reference/tube``      the tracking-error tube around the reference: a box of
                              half-size ``casc_bound_m`` (the bound is per axis)
``world/reference/buffer``    the planner's collision buffer around the reference: a
                              sphere of radius ``buffer_m`` (wireframe Ellipsoids3D)
``plots/...``                 time series (Scalars): tracking error and bound, s and
                              Phi, obstacle count N, buffer and planning latency,
                              estimates against truth (thrust gain, drag, state
                              estimation errors), throttles, disturbance
``channels/<name>``           every other logged channel, component by component
``events/...``, ``summary``   status, collision, emergency stops (TextLog); the flight
                              summary (TextDocument, static)
============================  =====================================================

The depth point clouds, the planner's map, the candidates it checked and the committed
and backup primitives are not in the log; pass them as ``events``
(:class:`CloudEvent`, :class:`MapEvent`, :class:`PlanEvent`) to have them drawn under
``world/camera/cloud``, ``world/planner/map`` and ``world/planner/...`` at their times.

Quaternions: tubefly's are Hamilton, **scalar first** ``[w, x, y, z]``, body -> world;
rerun takes **scalar last** ``[x, y, z, w]``. :func:`quat_wxyz_to_xyzw` converts them.

:func:`read_recording` reads a file back with rerun's own reader
(:class:`rerun.chunk.RrdReader`) and gives each entity's sample count, for tests and for
the note a flight leaves.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tubefly.sim.events import CloudEvent, MapEvent, PlanEvent, RecordingEvent
from tubefly.sim.log import FlightLog

if TYPE_CHECKING:
    from tubefly.world.forest import World

__all__ = [
    "MOTOR_NAMES",
    "TIMELINE",
    "CloudEvent",
    "EntityInfo",
    "MapEvent",
    "PlanEvent",
    "RecordingEvent",
    "default_blueprint",
    "quat_wxyz_to_xyzw",
    "read_recording",
    "record_flight",
    "scenario_world",
    "write_recording",
]

_TRACKED = "world/reference/buffer"

TIMELINE = "sim_time"
"""Name of the recording's only timeline: simulated time, s (a rerun duration timeline)."""

MOTOR_NAMES = ("front-right", "front-left", "rear-left", "rear-right")
"""Motor order of the throttle and rotor-speed channels (X frame)."""

_AXES = ("x", "y", "z")

# Colours, RGBA 0-255.
_POLE = (139, 101, 62, 255)
_BOX = (160, 160, 160, 255)
_SECTION = (90, 140, 90, 255)
_TRUTH = (30, 110, 230, 255)
_REFERENCE = (240, 140, 20, 255)
_ESTIMATE = (150, 60, 200, 255)
_TUBE = (240, 140, 20, 255)
_BUFFER = (220, 40, 40, 255)
_CLOUD = (40, 180, 200, 255)
_MAP = (120, 120, 120, 255)
_FREE = (40, 190, 60, 255)
_BLOCKED = (220, 50, 50, 255)
_COMMITTED = (20, 20, 20, 255)
_BACKUP = (230, 200, 20, 255)
_AXIS_COLORS = ((214, 39, 40, 255), (44, 160, 44, 255), (31, 119, 180, 255))
_MOTOR_COLORS = ((214, 39, 40, 255), (255, 127, 14, 255), (31, 119, 180, 255), (148, 103, 189, 255))
_GREY = (200, 200, 200, 255)
_FRONT = (230, 60, 60, 255)
_REAR = (60, 60, 230, 255)


# --------------------------------------------------------------------------- helpers


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Scalar-first ``[w, x, y, z]`` (tubefly) -> scalar-last ``[x, y, z, w]`` (rerun).

    Args:
        q: (4,) or (n, 4) quaternions, scalar first.

    Returns:
        The same quaternions, scalar last, as float64 (same shape).
    """
    q = np.asarray(q, dtype=np.float64)
    return q[..., [1, 2, 3, 0]]


def _channel(log: FlightLog, name: str, width: int | None = None) -> np.ndarray | None:
    """(n, width) float64 of a channel, or None if absent, of another width or all NaN."""
    if name not in log.data or name not in log.channels:
        return None
    arr = np.asarray(log.data[name], dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if width is not None and arr.shape[1] != width:
        return None
    if arr.size == 0 or not np.isfinite(arr).any():
        return None
    return arr


def _finite_rows(arr: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``arr`` (n, k) whose values are all finite."""
    return np.isfinite(arr).all(axis=1)


def _strip(points: np.ndarray) -> np.ndarray:
    """The finite rows of an (n, 3) polyline, float32-friendly."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return points[_finite_rows(points)]


def _lighter(color: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The colour blended halfway toward white (for bounds and true values)."""
    r, g, b, a = color
    return ((r + 255) // 2, (g + 255) // 2, (b + 255) // 2, a)


def _md_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value) if not isinstance(value, str) else value


def _summary_markdown(summary: dict[str, Any]) -> str:
    lines = ["# Flight summary", "", "| key | value |", "|---|---|"]
    lines += [f"| {k} | {_md_value(v)} |" for k, v in summary.items()]
    return "\n".join(lines) + "\n"


def _body_frame(arm_m: float) -> tuple[list[np.ndarray], np.ndarray]:
    """The X frame's two arms (line strips) and the rotor centres, body frame, m."""
    c = arm_m / math.sqrt(2.0)
    # front-right, front-left, rear-left, rear-right (x forward, y left)
    rotors = np.array([[c, -c, 0.0], [c, c, 0.0], [-c, c, 0.0], [-c, -c, 0.0]])
    arms = [np.array([rotors[0], rotors[2]]), np.array([rotors[1], rotors[3]])]
    return arms, rotors


# --------------------------------------------------------------------------- writing


class _Writer:
    """Logs one flight into a recording stream (the body of :func:`write_recording`)."""

    def __init__(self, rec: Any, log: FlightLog) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.log = log
        self.t = np.asarray(log["t"], dtype=np.float64).reshape(-1)
        self.used: set[str] = {"t"}

    # -- primitives ---------------------------------------------------------------

    def static(self, path: str, archetype: Any) -> None:
        self.rec.log(path, archetype, static=True)

    def columns(self, path: str, columns: Any, mask: np.ndarray | None = None) -> None:
        """Send ``columns`` (one row per log sample, or per ``mask`` row) on the timeline."""
        t = self.t if mask is None else self.t[mask]
        self.rec.send_columns(
            path, indexes=[self.rr.TimeColumn(TIMELINE, duration=t)], columns=columns
        )

    def series(
        self,
        path: str,
        values: np.ndarray,
        names: Sequence[str],
        *,
        colors: Sequence[tuple[int, int, int, int]] | None = None,
        dim: bool = False,
    ) -> None:
        """A (n, k) array as k named time series of one entity (NaN kept: gaps).

        Three columns get the axis colours (x red, y green, z blue), four the motor
        colours, unless ``colors`` is given; ``dim`` draws them lighter (bounds, truths).
        """
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 1:
            values = values[:, None]
        k = values.shape[1]
        if colors is None:
            colors = {3: _AXIS_COLORS, 4: _MOTOR_COLORS}.get(k)
        style: dict[str, Any] = {"names": list(names)}
        if colors is not None:
            style["colors"] = [_lighter(c) if dim else c for c in colors[:k]]
        self.static(path, self.rr.SeriesLines(**style))
        if k == 1:
            self.columns(path, self.rr.Scalars.columns(scalars=values[:, 0]))
        else:
            self.columns(path, self.rr.Scalars.columns(scalars=values))

    def points_over_time(
        self, path: str, positions: np.ndarray, color: Any, radius: float, label: str
    ) -> None:
        """One point per log sample (no point where the position is not finite)."""
        rr = self.rr
        ok = _finite_rows(positions)
        lengths = ok.astype(np.int64)
        self.static(
            path,
            rr.Points3D.from_fields(
                colors=[color], radii=[radius], labels=[label], show_labels=False
            ),
        )
        self.columns(path, rr.Points3D.columns(positions=positions[ok]).partition(lengths))

    # -- content ------------------------------------------------------------------

    def world(self, world: World | None) -> None:
        rr = self.rr
        self.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        if world is None:
            return
        poles = np.asarray(world.poles, dtype=np.float64).reshape(-1, 4)
        if len(poles):
            self.static(
                "world/poles",
                rr.Cylinders3D(
                    lengths=poles[:, 3],
                    radii=poles[:, 2],
                    centers=np.column_stack([poles[:, 0], poles[:, 1], poles[:, 3] / 2.0]),
                    colors=[_POLE],
                    fill_mode=rr.components.FillMode.Solid,
                ),
            )
        lo = np.asarray(world.bounds_min, dtype=np.float64)
        hi = np.asarray(world.bounds_max, dtype=np.float64)
        self.static(
            "world/bounds",
            rr.Boxes3D(
                mins=[lo],
                sizes=[hi - lo],
                colors=[_BOX],
                labels=[f"world box {world.name}"],
                show_labels=False,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        if world.sections:
            self.static(
                "world/sections",
                rr.Boxes3D(
                    mins=[[s.x_min, s.y_min, 0.0] for s in world.sections],
                    sizes=[[s.x_max - s.x_min, s.y_max - s.y_min, 0.01] for s in world.sections],
                    labels=[s.name for s in world.sections],
                    show_labels=False,
                    colors=[_SECTION],
                    fill_mode=rr.components.FillMode.MajorWireframe,
                ),
            )
        self.static(
            "world/start",
            rr.Points3D([world.start], radii=[0.15], colors=[(40, 190, 60, 255)], labels=["start"]),
        )
        self.static(
            "world/goal",
            rr.Points3D([world.goal], radii=[0.15], colors=[(220, 40, 40, 255)], labels=["goal"]),
        )

    def paths(self) -> None:
        rr = self.rr
        for name, channel, color in (
            ("truth", "truth_position", _TRUTH),
            ("reference", "ref_position", _REFERENCE),
            ("estimate", "est_position", _ESTIMATE),
        ):
            pos = _channel(self.log, channel, 3)
            if pos is None:
                continue
            strip = _strip(pos)
            if len(strip) >= 2:
                self.static(
                    f"world/paths/{name}",
                    rr.LineStrips3D(
                        [strip], colors=[color], radii=[0.02], labels=[name], show_labels=False
                    ),
                )

    def vehicle(self, arm_m: float) -> None:
        rr = self.rr
        pos = _channel(self.log, "truth_position", 3)
        quat = _channel(self.log, "truth_quat", 4)
        if pos is not None:
            self.used |= {"truth_position"}
            if quat is not None:
                self.used |= {"truth_quat"}
                ok = _finite_rows(pos) & _finite_rows(quat)
                q = quat[ok] / np.linalg.norm(quat[ok], axis=1, keepdims=True)
                cols = rr.Transform3D.columns(translation=pos[ok], quaternion=quat_wxyz_to_xyzw(q))
            else:
                ok = _finite_rows(pos)
                cols = rr.Transform3D.columns(translation=pos[ok])
            self.columns("world/vehicle", cols, mask=ok)
            arms, rotors = _body_frame(arm_m)
            self.static(
                "world/vehicle/body",
                rr.LineStrips3D(arms, colors=[(40, 40, 40, 255)], radii=[0.015]),
            )
            self.static(
                "world/vehicle/rotors",
                rr.Points3D(
                    rotors,
                    radii=[0.06],
                    colors=[_FRONT, _FRONT, _REAR, _REAR],
                    labels=list(MOTOR_NAMES),
                    show_labels=False,
                ),
            )
            self.static(
                "world/vehicle/forward",
                rr.Arrows3D(vectors=[[2.0 * arm_m, 0.0, 0.0]], colors=[(230, 60, 60, 255)]),
            )
        est = _channel(self.log, "est_position", 3)
        if est is not None:
            self.used |= {"est_position"}
            self.points_over_time("world/estimate", est, _ESTIMATE, 0.05, "estimate")

    def tube(self) -> None:
        rr = self.rr
        ref = _channel(self.log, "ref_position", 3)
        if ref is None:
            return
        self.used |= {"ref_position"}
        self.points_over_time("world/reference/point", ref, _REFERENCE, 0.05, "reference")
        bound = _channel(self.log, "casc_bound_m", 3)
        if bound is not None:
            ok = _finite_rows(ref) & _finite_rows(bound)
            self.static(
                "world/reference/tube",
                rr.Boxes3D.from_fields(
                    colors=[_TUBE],
                    fill_mode=rr.components.FillMode.MajorWireframe,
                    labels=["tube"],
                    show_labels=False,
                ),
            )
            self.columns(
                "world/reference/tube",
                rr.Boxes3D.columns(centers=ref[ok], half_sizes=bound[ok]).partition(
                    ok.astype(np.int64)
                ),
            )
        buffer = _channel(self.log, "buffer_m", 1)
        if buffer is not None:
            ok = _finite_rows(ref) & _finite_rows(buffer) & (buffer[:, 0] > 0.0)
            self.static(
                "world/reference/buffer",
                rr.Ellipsoids3D.from_fields(
                    colors=[_BUFFER],
                    fill_mode=rr.components.FillMode.MajorWireframe,
                    labels=["buffer"],
                    show_labels=False,
                ),
            )
            self.columns(
                "world/reference/buffer",
                rr.Ellipsoids3D.columns(
                    centers=ref[ok], half_sizes=np.repeat(buffer[ok], 3, axis=1)
                ).partition(ok.astype(np.int64)),
            )

    def plots(self, truth_drag_per_m: Sequence[float] | None) -> None:
        log = self.log
        truth = _channel(log, "truth_position", 3)
        ref = _channel(log, "ref_position", 3)
        if truth is not None and ref is not None:
            err = truth - ref
            self.series("plots/tracking_error/error", err, [f"error {a}" for a in _AXES])
            self.series(
                "plots/tracking_error/xy_norm",
                np.hypot(err[:, 0], err[:, 1]),
                ["horizontal error"],
                colors=[(230, 230, 230, 255)],
            )
        bound = _channel(log, "casc_bound_m", 3)
        if bound is not None:
            self.used.add("casc_bound_m")
            self.series(
                "plots/tracking_error/bound", bound, [f"bound {a}" for a in _AXES], dim=True
            )
        s = _channel(log, "casc_s_mps", 3)
        if s is not None:
            self.used.add("casc_s_mps")
            self.series("plots/sliding/s", s, [f"s {a}" for a in _AXES])
        phi = _channel(log, "casc_phi_mps", 3)
        if phi is not None:
            self.used.add("casc_phi_mps")
            self.series("plots/sliding/phi", phi, [f"Phi {a}" for a in _AXES], dim=True)
        for path, name, label, color in (
            ("plots/obstacles/count", "obstacle_count", "obstacle count N", (255, 127, 14, 255)),
            ("plots/planner/buffer_m", "buffer_m", "collision buffer (m)", _BUFFER),
            ("plots/planner/plan_latency_ms", "plan_latency_ms", "plan latency (ms)", _GREY),
            (
                "plots/estimates/thrust_gain/true",
                "b_inv_true_throttle_per_mps2",
                "true b^-1",
                _GREY,
            ),
        ):
            arr = _channel(log, name, 1)
            if arr is not None:
                self.used.add(name)
                self.series(path, arr, [label], colors=[color])
        hat = next(
            (
                (n, a)
                for n in ("b_inv_hat_throttle_per_mps2", "casc_b_inv_hat_throttle_per_mps2")
                if (a := _channel(log, n, 1)) is not None
            ),
            None,
        )
        if hat is not None:
            self.used.add(hat[0])
            self.series(
                "plots/estimates/thrust_gain/estimate",
                hat[1],
                ["estimated b^-1"],
                colors=[_AXIS_COLORS[2]],
            )
        drag = _channel(log, "casc_drag_hat_per_m", 3)
        if drag is not None:
            self.used.add("casc_drag_hat_per_m")
            self.series("plots/estimates/drag/estimate", drag, [f"drag hat {a}" for a in _AXES])
            if truth_drag_per_m is not None:
                true = np.broadcast_to(np.asarray(truth_drag_per_m, dtype=float), (len(self.t), 3))
                self.series(
                    "plots/estimates/drag/true", true, [f"true drag {a}" for a in _AXES], dim=True
                )
        for kind, est_name, truth_name in (
            ("position_error", "est_position", "truth_position"),
            ("velocity_error", "est_velocity", "truth_velocity"),
        ):
            e, tr = _channel(log, est_name, 3), _channel(log, truth_name, 3)
            if e is not None and tr is not None:
                self.used |= {est_name, truth_name}
                self.series(f"plots/estimation/{kind}", e - tr, [f"{kind} {a}" for a in _AXES])
        qe, qt = _channel(log, "est_quat", 4), _channel(log, "truth_quat", 4)
        if qe is not None and qt is not None:
            self.used.add("est_quat")
            dot = np.abs(np.sum(qe * qt, axis=1)) / (
                np.linalg.norm(qe, axis=1) * np.linalg.norm(qt, axis=1)
            )
            angle = np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))
            self.series("plots/estimation/attitude_error_deg", angle, ["attitude error (deg)"])
        thr = _channel(log, "throttle", 4)
        if thr is not None:
            self.used.add("throttle")
            self.series("plots/throttle", thr, list(MOTOR_NAMES))
        dist = _channel(log, "disturbance", 3)
        if dist is not None:
            self.used.add("disturbance")
            self.series("plots/disturbance", dist, [f"disturbance {a}" for a in _AXES])

    def remaining_channels(self) -> None:
        """Every channel not drawn above, as time series under ``channels/``."""
        for name, ch in self.log.channels.items():
            if name in self.used:
                continue
            arr = _channel(self.log, name)
            if arr is None:
                continue
            if arr.shape[1] == 1:
                names = [f"{name} ({ch.unit})"]
            elif arr.shape[1] == 3:
                names = [f"{name} {a}" for a in _AXES]
            elif arr.shape[1] == 4 and "quat" in name:
                names = [f"{name} {c}" for c in "wxyz"]
            elif arr.shape[1] == 4:
                names = [f"{name} {m}" for m in MOTOR_NAMES]
            else:
                names = [f"{name}[{k}]" for k in range(arr.shape[1])]
            self.series(f"channels/{name}", arr, names)

    def summary(self) -> None:
        rr = self.rr
        summary = self.log.summary
        if summary:
            self.static(
                "summary",
                rr.TextDocument(_summary_markdown(summary), media_type=rr.MediaType.MARKDOWN),
            )
        if not len(self.t):
            return
        status = summary.get("status")
        if status is not None:
            self.rec.set_time(TIMELINE, duration=float(self.t[-1]))
            level = "INFO" if status in ("GOAL_REACHED", "COMPLETED") else "ERROR"
            text = f"{status}: {summary.get('reason', '')}".rstrip(": ")
            self.rec.log("events/status", rr.TextLog(text, level=level))
        t_hit = summary.get("collision_time_s")
        pos = _channel(self.log, "truth_position", 3)
        if isinstance(t_hit, int | float) and pos is not None:
            k = int(np.clip(np.searchsorted(self.t, t_hit), 0, len(self.t) - 1))
            self.rec.set_time(TIMELINE, duration=float(t_hit))
            who = summary.get("collision_with") or "an obstacle"
            self.rec.log("events/collision", rr.TextLog(f"collision with {who}", level="ERROR"))
            self.rec.log(
                "world/collision",
                rr.Points3D([pos[k]], radii=[0.3], colors=[(255, 0, 0, 255)], labels=["collision"]),
            )

    def events(self, events: Sequence[RecordingEvent]) -> None:
        rr = self.rr
        pos = _channel(self.log, "truth_position", 3)
        for ev in sorted(events, key=lambda e: e.t):
            self.rec.set_time(TIMELINE, duration=float(ev.t))
            if isinstance(ev, CloudEvent):
                self.rec.log(
                    "world/camera/cloud",
                    rr.Points3D(_strip(ev.points), radii=[0.03], colors=[_CLOUD]),
                )
            elif isinstance(ev, MapEvent):
                self.rec.log(
                    "world/planner/map", rr.Points3D(_strip(ev.points), radii=[0.02], colors=[_MAP])
                )
            elif isinstance(ev, PlanEvent):
                for name, paths, color, radius in (
                    ("candidates_free", ev.candidates_free, _FREE, 0.01),
                    ("candidates_blocked", ev.candidates_blocked, _BLOCKED, 0.01),
                    ("committed", [] if ev.committed is None else [ev.committed], _COMMITTED, 0.03),
                    ("backup", [] if ev.backup is None else [ev.backup], _BACKUP, 0.025),
                ):
                    strips = [s for s in (_strip(p) for p in paths) if len(s) >= 2]
                    self.rec.log(
                        f"world/planner/{name}",
                        rr.LineStrips3D(strips, colors=[color], radii=[radius]),
                    )
                if ev.emergency_stop:
                    self.rec.log(
                        "events/emergency_stop",
                        rr.TextLog(f"emergency stop at t = {ev.t:.3f} s", level="WARN"),
                    )
                    if pos is not None and len(self.t):
                        k = int(np.clip(np.searchsorted(self.t, ev.t), 0, len(self.t) - 1))
                        self.rec.log(
                            "world/planner/emergency_stop",
                            rr.Points3D([pos[k]], radii=[0.2], colors=[(255, 140, 0, 255)]),
                        )
            else:
                raise TypeError(f"write_recording: unknown event {type(ev).__name__}")


def default_blueprint(*, follow_vehicle: bool = True, time_panel: Any = None) -> Any:
    """The viewer layout: the 3D world beside tabs of plots, the summary and the events.

    Args:
        follow_vehicle: the 3D view's camera tracks ``world/vehicle`` (orbit around it).
        time_panel: an optional ``rerun.blueprint.TimePanel`` (e.g. to start playing).
    """
    import rerun.blueprint as rrb

    eye = (
        rrb.EyeControls3D(
            position=[-6.0, -5.0, 4.0], look_target=[0.0, 0.0, 1.0], tracking_entity=_TRACKED
        )
        if follow_vehicle
        else None
    )

    def plot(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="world", eye_controls=eye),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    plot("plots/tracking_error", "tracking error and bound (m)"),
                    plot("plots/sliding", "s and Phi (m/s)"),
                    plot("plots/estimation", "state estimation errors"),
                    plot("plots/estimates", "parameter estimates against truth"),
                ),
                rrb.Tabs(
                    plot("plots/throttle", "throttles"),
                    plot("plots/obstacles", "obstacle count N"),
                    plot("plots/planner", "buffer and planning latency"),
                    plot("plots/disturbance", "disturbance (m/s^2)"),
                    plot("channels", "other channels"),
                    rrb.TextDocumentView(origin="summary", name="summary"),
                ),
            ),
            column_shares=[3, 2],
        ),
        *([time_panel] if time_panel is not None else []),
        collapse_panels=False,
    )


def write_recording(
    log: FlightLog,
    world: World | None,
    path: str | Path,
    *,
    events: Sequence[RecordingEvent] | None = None,
    truth_drag_per_m: Sequence[float] | None = None,
    arm_length_m: float = 0.15,
    application_id: str = "tubefly",
    blueprint: Any = None,
) -> Path:
    """Write the flight as a rerun recording file (``.rrd``), headless; return its path.

    Args:
        log: the flight's log (its ``t`` column is the timeline, simulated seconds).
        world: the world it flew in (poles, box, start, goal), or None (hover, track).
        path: the ``.rrd`` file to write; its folder is created. Written to a temporary
            file in the same folder first, then renamed.
        events: optional point clouds, planner maps and planning cycles (see
            :class:`CloudEvent`, :class:`MapEvent`, :class:`PlanEvent`), drawn at their times.
        truth_drag_per_m: the true drag coefficients (3,), 1/m, drawn beside CASC's estimate.
        arm_length_m: arm length of the drawn X frame, m (drawing only).
        application_id: rerun's application id (the viewer groups recordings by it).
        blueprint: the viewer layout stored in the file (default :func:`default_blueprint`).

    Raises:
        ValueError: the log has no ``t`` channel.
    """
    import rerun as rr

    if "t" not in log.data:
        raise ValueError("write_recording: the log has no 't' channel")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".rrd.tmp")
    os.close(fd)
    try:
        rec = rr.RecordingStream(application_id, send_properties=True)
        try:
            rec.set_log_tick_enabled(False)
            rec.set_log_time_enabled(False)
            rec.save(tmp, default_blueprint=blueprint or default_blueprint())
            name = log.summary.get("scenario", "flight")
            rec.send_recording_name(f"{name} {log.summary.get('controller', '')}".strip())
            writer = _Writer(rec, log)
            writer.world(world)
            writer.paths()
            writer.vehicle(arm_length_m)
            writer.tube()
            writer.plots(truth_drag_per_m)
            writer.remaining_channels()
            writer.summary()
            if events:
                writer.events(events)
            rec.flush()
        finally:
            rec.disconnect()  # closes the file sink, which writes the footer
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def scenario_world(scenario: Any) -> World | None:
    """The world a scenario flies in, resolved as the flight loop resolves it; or None.

    Args:
        scenario: a :class:`tubefly.sim.scenario.Scenario` (``world``, ``seed``).
    """
    from tubefly.world.forest import resolve_world

    if getattr(scenario, "world", None) is None:
        return None
    seed = scenario.seed if scenario.world.seed is None else scenario.world.seed
    return resolve_world(scenario.world.name, seed, **scenario.world.options())


def record_flight(
    log: FlightLog,
    scenario: Any,
    directory: str | Path,
    *,
    events: Sequence[RecordingEvent] | None = None,
    name: str = "flight.rrd",
) -> Path:
    """Write ``directory/flight.rrd`` for a flight of ``scenario``: its world and true drag.

    What ``tubefly fly ... --out DIR`` calls after the flight.
    """
    truth = scenario.truth_vehicle()
    rotors = getattr(truth, "rotors", None)
    arm = float(getattr(rotors, "arm_length_m", 0.15))
    return write_recording(
        log,
        scenario_world(scenario),
        Path(directory) / name,
        events=events,
        truth_drag_per_m=[float(d) for d in truth.drag],
        arm_length_m=arm,
    )


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class EntityInfo:
    """What one entity of a recording holds (:func:`read_recording`).

    Attributes:
        samples: distinct times on the timeline at which the entity was logged (0 for an
            entity logged only as static).
        static: whether it has static data (logged once, valid at every time).
        components: the component columns logged on it (e.g. ``Scalars:scalars``).
        timelines: the timelines its temporal data is indexed by.
        static_instances: the most instances any static component of it holds (e.g. the
            number of cylinders of ``/world/poles``); 0 without static data.
    """

    samples: int
    static: bool
    components: tuple[str, ...]
    timelines: tuple[str, ...] = ()
    static_instances: int = 0


def read_recording(path: str | Path, timeline: str = TIMELINE) -> dict[str, EntityInfo]:
    """Read an ``.rrd`` back with rerun's reader: entity path -> :class:`EntityInfo`.

    Uses :class:`rerun.chunk.RrdReader` (rerun-sdk >= 0.41) on the file's first recording
    (the blueprint stored beside it is ignored). Entity paths are as logged, with a
    leading ``/`` (e.g. ``/world/vehicle``); rerun's own ``/__properties`` entity is
    included. ``samples`` counts the distinct times on ``timeline``.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    times: dict[str, set[int]] = {}
    static: dict[str, bool] = {}
    components: dict[str, set[str]] = {}
    timelines: dict[str, set[str]] = {}
    instances: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path
        times.setdefault(entity, set())
        timelines.setdefault(entity, set())
        static[entity] = static.get(entity, False) or chunk.is_static
        batch = chunk.to_record_batch()
        for fld, col in zip(batch.schema, batch.columns, strict=True):
            meta = {k.decode(): v.decode() for k, v in (fld.metadata or {}).items()}
            if meta.get("rerun:kind") != "data":
                continue
            components.setdefault(entity, set()).add(meta.get("rerun:component", fld.name))
            if chunk.is_static and pa.types.is_list(col.type):
                n = pc.sum(pc.list_value_length(col)).as_py() or 0
                instances[entity] = max(instances.get(entity, 0), int(n))
        if not chunk.is_static:
            timelines[entity].update(chunk.timeline_names)
            if timeline in batch.schema.names:
                col = batch.column(timeline).cast(pa.int64())
                times[entity].update(v for v in col.to_pylist() if v is not None)
    return {
        e: EntityInfo(
            samples=len(times[e]),
            static=static[e],
            components=tuple(sorted(components.get(e, ()))),
            timelines=tuple(sorted(timelines[e])),
            static_instances=instances.get(e, 0),
        )
        for e in sorted(times)
    }
