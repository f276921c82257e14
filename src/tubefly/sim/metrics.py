"""Flight metrics computed from the log (truth minus reference, estimates minus truth).

Windows, all from the log alone:

- tracking errors and the tube (``tube_ratio_max``, ``frac_within_bound``) from the first
  commanded motion (the first sample whose reference has moved or has a velocity): the
  take-off and any reaching phase are counted, never skipped;
- the thrust-gain error over the whole airborne flight (the true position above its
  start by more than ``AIRBORNE_M``), as its maximum, its time average and the share of
  the airborne time within 10 % (the paper's claim, Fig. 12a);
- the drag estimates per axis, time-averaged over the cruise (airborne, the reference's
  horizontal speed at least ``CRUISE_FRACTION`` of its maximum in the flight).

The true thrust gain b^-1 of CASC's model accel = b u (u: collective throttle along z_B,
through the ESC lag) is, for a nonlinear rotor map, the secant at the operating point:
b^-1_true = m * delta / sum_i F_i, with F_i = k w_i^2 the true rotor forces and delta the
mean throttle the rotor speeds w_i stand for in steady state (``Flight._true_b_inv``:
where the rotors are, after the ESC lag, not the command of the instant they have not
reached). So the true b^-1 moves with the throttle (the secant of a convex map), while
CASC estimates one constant: the error is largest where the throttle changes fastest
(take-off, stops).

The tube is stated on the flight software's estimate (CASC's s is computed from it):
``tube_ratio_max_estimate`` is max |estimate - reference| / bound, what the guarantee
covers; ``tube_ratio_max`` is the same with the truth, which adds the estimation error.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tubefly.sim.log import FlightLog
from tubefly.sim.scenario import Scenario
from tubefly.world.collision import pole_distances_nb
from tubefly.world.forest import World

AIRBORNE_M = 0.02
"""Height above the start (true position) from which the vehicle counts as airborne, m."""
CRUISE_FRACTION = 0.8
"""The cruise: the reference's horizontal speed at least this share of its maximum."""
MOTION_TOL = 1e-6
"""A reference has moved once its position changed or its speed exceeds this, m, m/s."""


def _r(value: float | None, digits: int = 5) -> float | None:
    if value is None or not np.isfinite(value):
        return None
    return round(float(value), digits)


TRACKING_KEYS = (
    "peak_xy_error_m",
    "rms_xy_error_m",
    "peak_z_error_m",
    "tube_ratio_max",
    "tube_ratio_max_estimate",
    "frac_within_bound",
    "reaching_time_s",
    "frac_in_layer",
    "bound_min_m",
    "bound_max_m",
    "K_median_xy_mps2",
    "K_max_mps2",
    "thrust_gain_max_rel_error",
    "thrust_gain_mean_rel_error",
    "thrust_gain_frac_within_10pct",
    "drag_x_rel_error_mean",
    "drag_y_rel_error_mean",
    "drag_z_rel_error_mean",
)
"""Summary keys of :func:`tracking_metrics` (floats or None)."""

ESTIMATION_KEYS = (
    "estimation_rms_position_m",
    "estimation_rms_velocity_mps",
    "estimation_rms_attitude_deg",
)
"""Summary keys of :func:`estimation_metrics` (floats or None)."""


def first_motion_index(log: FlightLog) -> int | None:
    """Index of the first log sample whose reference has moved (or moves), or None."""
    if len(log) == 0:
        return None
    rp, rv = log["ref_position"], log["ref_velocity"]
    moved = (np.abs(rp - rp[0]).max(axis=1) > MOTION_TOL) | (np.abs(rv).max(axis=1) > MOTION_TOL)
    moved &= np.isfinite(rp).all(axis=1)
    return int(np.argmax(moved)) if moved.any() else None


def _tube_metrics(log: FlightLog, i0: int, eta_mps2: float | None) -> dict[str, Any]:
    """The tube's keys from sample ``i0`` on (CASC flights only)."""
    out: dict[str, Any] = {}
    bound = log["casc_bound_m"][i0:]
    ref = log["ref_position"][i0:]
    err = log["truth_position"][i0:] - ref
    err_est = log["est_position"][i0:] - ref
    ok = np.isfinite(err).all(axis=1) & np.isfinite(bound).all(axis=1)
    if not ok.any():
        return out
    out["tube_ratio_max"] = _r(np.max(np.abs(err[ok]) / bound[ok]))
    est_ok = ok & np.isfinite(err_est).all(axis=1)
    if est_ok.any():
        out["tube_ratio_max_estimate"] = _r(np.max(np.abs(err_est[est_ok]) / bound[est_ok]))
    out["frac_within_bound"] = _r((np.abs(err[ok]) <= bound[ok]).all(axis=1).mean())
    out["bound_min_m"] = _r(bound[ok, :2].min())
    out["bound_max_m"] = _r(bound[ok, :2].max())
    s, phi = log["casc_s_mps"][i0:], log["casc_phi_mps"][i0:]
    if eta_mps2 is not None and eta_mps2 > 0:
        # the budget's reaching time from s at the first motion: (|s| - Phi)+ / eta
        reach = float(np.max(np.maximum(np.abs(s[0]) - phi[0], 0.0))) / eta_mps2
        out["reaching_time_s"] = _r(reach, 4)
        t = log["t"][i0:]
        after = (t >= t[0] + reach) & np.isfinite(s).all(axis=1)
        if after.any():
            inside = (np.abs(s[after]) <= phi[after] * (1.0 + 1e-9)).all(axis=1)
            out["frac_in_layer"] = _r(inside.mean())
    if "casc_K_mps2" in log.data:
        K = log["casc_K_mps2"][i0:][ok]
        out["K_median_xy_mps2"] = _r(np.median(K[:, :2]), 4)
        out["K_max_mps2"] = _r(K.max(), 4)
    return out


def tracking_metrics(
    log: FlightLog, scenario: Scenario, drag_true: np.ndarray, *, eta_mps2: float | None = None
) -> dict[str, Any]:
    """The summary keys of a tracking flight (None where a quantity does not apply).

    ``eta_mps2``: the reaching margin of CASC's budget (for ``reaching_time_s``; None:
    not reported). ``scenario`` is accepted for the callers' sake (the windows come from
    the log).
    """
    out: dict[str, Any] = dict.fromkeys(TRACKING_KEYS)
    i0 = first_motion_index(log)
    if i0 is None:
        return out
    err = log["truth_position"][i0:] - log["ref_position"][i0:]
    ok = np.isfinite(err).all(axis=1)
    if ok.any():
        xy = np.linalg.norm(err[ok, :2], axis=1)
        out["peak_xy_error_m"] = _r(xy.max())
        out["rms_xy_error_m"] = _r(np.sqrt(np.mean(xy**2)))
        out["peak_z_error_m"] = _r(np.abs(err[ok, 2]).max())
    if "casc_bound_m" in log.data:
        out.update(_tube_metrics(log, i0, eta_mps2))
    z = log["truth_position"][:, 2]
    airborne = z > z[0] + AIRBORNE_M
    b_hat, b_true = log["b_inv_hat_throttle_per_mps2"], log["b_inv_true_throttle_per_mps2"]
    gain_ok = airborne & np.isfinite(b_hat) & np.isfinite(b_true)
    if gain_ok.any():
        rel = np.abs(b_hat[gain_ok] - b_true[gain_ok]) / b_true[gain_ok]
        out["thrust_gain_max_rel_error"] = _r(rel.max())
        out["thrust_gain_mean_rel_error"] = _r(rel.mean())
        out["thrust_gain_frac_within_10pct"] = _r(np.mean(rel <= 0.10))
    if "casc_drag_hat_per_m" in log.data:
        v_ref = np.linalg.norm(log["ref_velocity"][:, :2], axis=1)
        cruise = airborne & (v_ref >= CRUISE_FRACTION * np.nanmax(v_ref)) & (v_ref > 0)
        c_hat = log["casc_drag_hat_per_m"]
        for i, axis in enumerate("xyz"):
            if drag_true[i] > 0 and cruise.any():
                rel = np.abs(c_hat[cruise, i] - drag_true[i]) / drag_true[i]
                out[f"drag_{axis}_rel_error_mean"] = _r(float(np.mean(rel)))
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


def reference_clearance(log: FlightLog, world: World) -> dict[str, Any]:
    """How near the reference came to the buffer of a true obstacle (truth; metrics only).

    ``reference_clearance_min_m``: the least, over the samples with a buffer, of the
    reference's distance to the nearest pole surface minus the buffer the planner flew
    with (m). The planner's invariant (``SAFETY.md``) keeps it >= 0 up to the map's
    noise; negative means the reference entered an obstacle's buffer (an unseen pole
    beside the path, a wrong map), whether or not the vehicle then touched it.
    ``reference_clearance_min_time_s``: when.
    """
    none = {"reference_clearance_min_m": None, "reference_clearance_min_time_s": None}
    if len(log) == 0 or "buffer_m" not in log.data or world.geometry.poles.shape[0] == 0:
        return none
    buffer = np.ravel(log["buffer_m"])
    ref = np.ascontiguousarray(log["ref_position"], dtype=np.float64)
    rows = np.isfinite(buffer) & np.isfinite(ref).all(axis=1)
    if not rows.any():
        return none
    margin = pole_distances_nb(ref[rows], *world.geometry.args) - buffer[rows]
    k = int(np.argmin(margin))
    return {
        "reference_clearance_min_m": _r(float(margin[k]), 4),
        "reference_clearance_min_time_s": _r(float(np.ravel(log["t"])[rows][k]), 4),
    }
