"""Flight metrics computed from the log (truth minus reference, estimates minus truth).

Windows (s): tracking errors from ``mission.tracking_start_s`` (the start of the
figure-eight, or of the hover hold); the bound check from 2 s later; the thrust-gain
error from 1 s after the climb ends ("after take-off settles").

The true thrust gain b^-1 of CASC's model accel = b u (u: collective throttle along z_B)
is, for a nonlinear rotor map, the secant at the operating point: b^-1_true =
m * delta / (4 F(delta)), with delta the collective (mean) throttle commanded and F the
true steady-state rotor force. (Differential throttles for moments are left out: with a
convex F they add a little collective thrust, which CASC sees as a model error.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tubefly.sim.log import FlightLog
from tubefly.sim.scenario import Scenario


def _r(value: float | None, digits: int = 5) -> float | None:
    if value is None or not np.isfinite(value):
        return None
    return round(float(value), digits)


TRACKING_KEYS = (
    "peak_xy_error_m",
    "rms_xy_error_m",
    "peak_z_error_m",
    "frac_within_bound",
    "bound_min_m",
    "bound_max_m",
    "thrust_gain_max_rel_error",
    "drag_x_rel_error_final",
)
"""Summary keys of :func:`tracking_metrics` (floats or None)."""

ESTIMATION_KEYS = (
    "estimation_rms_position_m",
    "estimation_rms_velocity_mps",
    "estimation_rms_attitude_deg",
)
"""Summary keys of :func:`estimation_metrics` (floats or None)."""


def tracking_metrics(log: FlightLog, scenario: Scenario, drag_true: np.ndarray) -> dict[str, Any]:
    """The summary keys of a tracking flight (None where a quantity does not apply)."""
    out: dict[str, Any] = dict.fromkeys(TRACKING_KEYS)
    if len(log) == 0:
        return out
    t = log["t"]
    mission = scenario.mission
    err = log["truth_position"] - log["ref_position"]
    track = (t >= mission.tracking_start_s) & np.isfinite(err).all(axis=1)
    if track.any():
        xy = np.linalg.norm(err[track, :2], axis=1)
        out["peak_xy_error_m"] = _r(xy.max())
        out["rms_xy_error_m"] = _r(np.sqrt(np.mean(xy**2)))
        out["peak_z_error_m"] = _r(np.abs(err[track, 2]).max())
    if "casc_bound_m" in log.data:
        bound = log["casc_bound_m"]
        inside = (t >= mission.tracking_start_s + 2.0) & np.isfinite(err).all(axis=1)
        if inside.any():
            ok = (np.abs(err[inside]) <= bound[inside]).all(axis=1)
            out["frac_within_bound"] = _r(ok.mean())
            out["bound_min_m"] = _r(bound[inside, :2].min())
            out["bound_max_m"] = _r(bound[inside, :2].max())
    settled = t >= mission.takeoff_end_s + 1.0
    b_hat, b_true = log["b_inv_hat_throttle_per_mps2"], log["b_inv_true_throttle_per_mps2"]
    gain_ok = settled & np.isfinite(b_hat) & np.isfinite(b_true)
    if gain_ok.any():
        out["thrust_gain_max_rel_error"] = _r(
            np.max(np.abs(b_hat[gain_ok] - b_true[gain_ok]) / b_true[gain_ok])
        )
    if "casc_drag_hat_per_m" in log.data and drag_true[0] > 0:
        c_hat = log["casc_drag_hat_per_m"][-1, 0]
        out["drag_x_rel_error_final"] = _r(abs(c_hat - drag_true[0]) / drag_true[0])
    return out


def estimation_metrics(log: FlightLog, from_s: float) -> dict[str, Any]:
    """RMS of estimate minus truth from ``from_s`` (the observer's ground start is over).

    Position and velocity: RMS of the error norm; attitude: RMS of the error angle.
    """
    if len(log) == 0:
        return dict.fromkeys(ESTIMATION_KEYS)
    m = log["t"] >= from_s
    dp = np.linalg.norm(log["est_position"][m] - log["truth_position"][m], axis=1)
    dv = np.linalg.norm(log["est_velocity"][m] - log["truth_velocity"][m], axis=1)
    dot = np.abs(np.sum(log["est_quat"][m] * log["truth_quat"][m], axis=1))
    angle = np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))
    rms = [np.sqrt(np.mean(e**2)) if e.size else np.nan for e in (dp, dv, angle)]
    return {k: _r(v, 6) for k, v in zip(ESTIMATION_KEYS, rms, strict=True)}


def control_effort(log: FlightLog, hover_throttle: float) -> dict[str, Any]:
    """Control effort: integral over the flight of sum_i (throttle_i - hover)^2, s.

    ``hover_throttle`` is the true vehicle's; the squared deviation from it measures the
    control activity beyond holding the vehicle up (rejecting wind, maneuvering). Also
    per second of flight, to compare flights of different lengths.
    """
    if len(log) < 2:
        return {"control_effort_throttle2_s": None, "control_effort_per_s": None}
    t = log["t"]
    dev = np.sum((log["throttle"] - hover_throttle) ** 2, axis=1)
    ok = np.isfinite(dev)
    dt = float(np.median(np.diff(t)))
    effort = float(np.sum(dev[ok]) * dt)
    duration = float(t[-1] - t[0])
    return {
        "control_effort_throttle2_s": _r(effort, 6),
        "control_effort_per_s": _r(effort / duration, 6) if duration > 0 else None,
    }


def section_metrics(
    log: FlightLog, sections: list[tuple[str, float, float]], hover_throttle: float
) -> dict[str, Any]:
    """Per-section figures of a flight through a world.

    ``sections``: (name, x_min, x_max), membership from the true position. Per section:
    the mean boundary-layer thickness Phi (x axis, m/s; CASC only) and the control effort
    per second spent there (the mean of sum_i (throttle_i - hover)^2, see
    :func:`control_effort`).
    """
    if len(log) == 0:
        return {}
    x = log["truth_position"][:, 0]
    dev = np.sum((log["throttle"] - hover_throttle) ** 2, axis=1)
    out: dict[str, Any] = {}
    for name, lo, hi in sections:
        m = (x >= lo) & (x < hi) & np.isfinite(dev)
        if "casc_phi_mps" in log.data:
            phi = log["casc_phi_mps"][:, 0]
            out[f"phi_mean_{name}_mps"] = _r(float(np.mean(phi[m]))) if m.any() else None
        out[f"control_effort_per_s_{name}"] = _r(float(np.mean(dev[m])), 6) if m.any() else None
    return out
