"""The bridge between a :class:`~tubefly.sim.loop.Flight` and its compiled loop.

:func:`not_covered` says why a flight cannot fly in the compiled loop (or None);
:class:`CompiledLoop` gathers the flight's arrays for :func:`tubefly.sim.kernel.fly_ticks`,
draws each window's noise from the flight's generators, samples its reference, and
copies the few scalars the Python objects keep (observer counters, monitor, IMU biases,
pending poses) in and out, so that the objects read the same as after the Python loop.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from tubefly.control.kernel import (
    N_CMD,
    command_of,
)
from tubefly.dynamics.disturbance import (
    ConstantDisturbance,
    DrydenGusts,
    NoDisturbance,
    SineDisturbance,
    StepDisturbance,
)
from tubefly.dynamics.disturbance.dryden import _INDEX_EPS
from tubefly.estimation import observer as observer_module
from tubefly.estimation.observer import ErrorStateObserver
from tubefly.sim import kernel as K  # noqa: N812  (its names read as K.F_*, K.EV_*)
from tubefly.sim.faults import NEVER, SlowDownReference
from tubefly.sim.mission import mission_parameters, mission_table
from tubefly.types import ActuatorMode, Command, ImuSample, PoseSample, Reference, State
from tubefly.world.forest import WorldGeometry

Flight = Any  # tubefly.sim.loop.Flight (which imports this module)

_CAUSES = {K.CAUSE_NONE: None, K.CAUSE_OBSERVER: "observer", K.CAUSE_SLIDING: "sliding"}


def not_covered(flight: Flight) -> str | None:
    """Why ``flight`` flies in the Python loop, or None: the compiled loop covers it.

    Covered: the CASC and PID position loops (and pid-matched) with the sliding attitude
    loop on throttles, the error-state observer without a latency uncertainty, the
    shipped disturbance profiles (none, constant, sine, steps, gusts), no injected
    faults, the scenario's R-TIP planner or any other reference source; the stepping API
    (pauses) and ``should_stop``. Not covered: SE(3) and other position loops, a
    controller or estimator of the caller's own, the perfect-state ablation, faults.
    """
    step = getattr(flight.controller, "compiled_step", None)
    if step is None or step() is None:
        return "controller: not a CASC or PID FlightController"
    if flight.controller.output is not ActuatorMode.THROTTLES:
        return "controller: output is not throttles"
    est = flight.estimator
    if type(est) is not ErrorStateObserver:
        return f"estimator: {est.name}"
    if est.pose_latency_uncertainty_s > 0.0:
        return "estimator: pose latency uncertainty"
    if type(flight.disturbance) not in _DISTURBANCES:
        return f"disturbance: {type(flight.disturbance).__name__}"
    faults = flight.scenario.faults
    if flight.fault_schedule.next_tick != NEVER or faults.pose_dropouts_s or faults.pose_outliers:
        return "faults injected"
    if flight.monitor.fault_starts:
        return "faults injected"
    rates = flight.scenario.rates
    ctrl = rates.ticks("control_hz")
    if rates.ticks("camera_hz") % ctrl:
        return "rates: the camera period is not a multiple of the control period"
    return None


def _disturbance(dist: Any) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(kind, parameters, vectors, times) of a shipped profile for ``disturbance_at``.

    Writable copies: numba compiles a kernel of its own for read-only arrays.
    """
    par = np.zeros(7)
    par[K.DP_PERIOD] = np.nan
    times = np.zeros(1)
    vectors = np.zeros((1, 3))
    if type(dist) is NoDisturbance:
        return K.D_NONE, par, vectors, times
    par[K.DP_START] = dist._start_s
    if type(dist) is ConstantDisturbance:
        return K.D_CONSTANT, par, np.array([dist._vector]), times
    if type(dist) is SineDisturbance:
        par[K.DP_OMEGA], par[K.DP_PHASE] = dist._omega_radps, dist._phase_rad
        return K.D_SINE, par, np.array([dist._peak]), times
    if type(dist) is StepDisturbance:
        if dist._period_s is not None:
            par[K.DP_PERIOD] = dist._period_s
        return K.D_STEPS, par, np.array(dist._vectors), np.array(dist._times_array)
    par[K.DP_INV_DT], par[K.DP_EPS], par[K.DP_LAST] = dist._inv_dt, _INDEX_EPS, dist._last
    return K.D_DRYDEN, par, np.array(dist._values), times


_DISTURBANCES = (NoDisturbance, ConstantDisturbance, SineDisturbance, StepDisturbance, DrydenGusts)


def _full_speed(source: Any) -> Any:
    """The mission behind a slowed clock that has never slowed (its times are t itself)."""
    if type(source) is SlowDownReference:
        untouched = source._r0 == source._r1 == 1.0 and source._pending is None
        if untouched and source._t0 == 0.0 and source._tau0 == 0.0:
            return source.inner
    return source


def _pose_row(pose: PoseSample) -> np.ndarray:
    """A pose as the kernel keeps it: stamp, arrival, position (3), quat (4)."""
    return np.concatenate(([pose.stamp_s, pose.arrival_s], pose.position, pose.quat))


def _pose_sample(row: np.ndarray) -> PoseSample:
    """The pose of a kernel row."""
    return PoseSample(float(row[0]), float(row[1]), row[2:5].copy(), row[5:9].copy())


def _count(every: int, first: int, last: int) -> int:
    """How many multiples of ``every`` lie in [first, last]."""
    return 0 if last < first else last // every - (first - 1) // every


class CompiledLoop:
    """One flight's arrays for the compiled loop, and the copies in and out of it."""

    def __init__(self, flight: Flight, lo: np.ndarray, hi: np.ndarray, limit: float) -> None:
        self.flight = fl = flight
        sc = fl.scenario
        rates = sc.rates
        self.every = np.array(
            [rates.ticks(r) for r in ("imu_hz", "pose_hz", "control_hz", "log_hz")],
            dtype=np.int64,
        )
        self.dist = _disturbance(fl.disturbance)
        imu = fl.imu
        self.imu_par = np.array([imu._accel_std, imu._gyro_std, imu._accel_walk, imu._gyro_walk])
        self.imu_bias = np.zeros(6)
        pose = fl.pose
        self.pose_par = np.array(
            [pose.params.position_noise_std_m, pose._att_std_rad, pose.params.latency_s]
        )
        self.pending = np.zeros((K.N_PENDING, 9))
        self.pending_meta = np.zeros(2, dtype=np.int64)
        ob: ErrorStateObserver = fl.estimator  # type: ignore[assignment]
        self.obs = (ob._t_hist, ob._x_hist, ob._P_hist, ob._u_hist, ob._meta, ob._psd, ob._aux)
        self.obs = (*self.obs, ob._r_var)
        self.o = np.zeros(K.N_O)
        self.op = np.zeros(K.N_OP)
        self.op[:] = (
            np.nan if ob.pose_latency_s is None else ob.pose_latency_s,
            ob._gate,
            ob.max_consecutive_rejections,
            ob._vel_reset_var,
            float(ob.adapt_pose_noise),
            ob.degraded_after_s,
            observer_module.NOISE_ADAPT_RATE,
            observer_module.NOISE_SCALE_MAX,
            ob.init_duration_s,
        )
        # the ground initialisation's buffers (a pose arrives every 32 ms: one spare second)
        n_imu = math.ceil((ob.init_duration_s + 1.0) * ob.imu_rate_hz) + 8
        self.pre = (
            np.zeros((n_imu, 6)),
            np.zeros((256, 9)),
            np.zeros(2, dtype=np.int64),
            np.zeros(9),
            np.zeros(3),
            np.zeros(6),
        )
        kind, gains, scal, c = fl.controller.compiled_step()  # type: ignore[misc]
        self.kind, self.gains, self.scal, self.c = kind, gains, scal, c
        self.log_consts = np.array([fl._mass_nominal_over_4, ob.degraded_after_s])
        r = fl.truth.rotors
        self.truth_b = np.array(
            [
                fl.truth.body.mass_kg,
                r.thrust_coefficient_N_per_radps2,
                r.rotor_speed_max_radps,
                r.idle_fraction,
            ]
        )
        self.in_world = fl.world is not None
        self.lo, self.hi, self.limit = lo, hi, float(limit)
        self.goal = np.full(3, np.nan)
        if fl.world is not None:
            w = fl.world
            if fl.perception is not None:  # a world mission flies to the goal
                self.goal = np.asarray(w.goal, dtype=float).copy()
            # writable copies: numba compiles a kernel of its own for read-only arrays
            arrays = (*w.geometry.args, w.bounds_min, w.bounds_max)
            self.geometry = tuple(np.require(a, requirements="W") for a in arrays)
        else:
            g = WorldGeometry.build(np.zeros((0, 4)), lo, hi)
            self.geometry = (*g.args, lo, hi)
        self.mission_airborne = np.zeros(1)
        self.m = np.zeros(K.N_M)
        mon = fl.monitor
        self.mp = np.array(
            [
                mon.persist_n,
                mon.clear_s,
                float(mon.reference is not None),
                math.inf,
                float(fl._outside_layer is not None),
            ]
        )
        self.f = np.zeros(K.N_F)
        self.est, self.d = np.zeros(K.N_EST), np.zeros(3)
        self.ref, self.cmd = np.zeros(K.N_REF), np.zeros(N_CMD)
        self.signals = (self.est, self.d, self.ref, self.cmd)
        self.log_meta = np.zeros(1, dtype=np.int64)
        self.log_extra = np.zeros(0 if fl.perception is None else 3)
        diag = 19 if kind == 0 else 3
        width = K.LOG_BASE_COLUMNS + diag + self.log_extra.size
        if fl.recorder.buffer.shape[1] != width:
            raise RuntimeError(f"compiled loop: the log has {fl.recorder.buffer.shape[1]} columns")
        self._imu_saved: Any = None
        self._pose_saved: Any = None

    # ------------------------------------------------------------------ in and out
    def enter(self, airborne: bool, mission_airborne: np.ndarray) -> None:
        """Copy the Python objects' state in (once, when the compiled loop takes over)."""
        fl = self.flight
        self.imu_bias[0:3] = fl.imu.accel_bias
        self.imu_bias[3:6] = fl.imu.gyro_bias
        pend = list(fl.pose._pending)
        self.pending_meta[:] = (0, len(pend))
        for i, s in enumerate(pend):
            self.pending[i, 0:2] = (s.stamp_s, s.arrival_s)
            self.pending[i, 2:5] = s.position
            self.pending[i, 5:9] = s.quat
        fl.pose._pending.clear()
        ob = fl.estimator
        self._observer_in(ob)
        mon = fl.monitor
        nan = math.nan
        cause = {None: K.CAUSE_NONE, "observer": K.CAUSE_OBSERVER, "sliding": K.CAUSE_SLIDING}
        self.m[:] = (
            float(mon.active),
            cause[mon.cause],
            cause[mon.first_cause],
            nan if mon.first_time_s is None else mon.first_time_s,
            nan if mon.first_after_fault_s is None else mon.first_after_fault_s,
            mon.count,
            mon.total_s,
            mon._over,
            mon._last_bad_s,
            nan if mon._last_t is None else mon._last_t,
        )
        self.f[K.F_AIRBORNE] = float(airborne)
        self.f[K.F_MIN_CLEARANCE] = fl.min_clearance_m
        self.mission_airborne = mission_airborne

    def _observer_in(self, ob: ErrorStateObserver) -> None:
        """The observer's scalars, and its ground initialisation so far, into the arrays."""
        self.o[: K.O_INITIALISED] = (
            ob.noise_scale,
            ob._t_init,
            ob._t_last_imu,
            ob._t_last_accepted,
            ob._accepted,
            ob._rejected,
            ob._stale,
            ob._resets,
            ob._consecutive_rejections,
            ob._last_nis,
            ob._nis_sum,
        )
        self.o[K.O_INITIALISED] = float(ob.initialised)
        self.o[K.O_T_FIRST_IMU] = math.nan if ob._t_first_imu is None else ob._t_first_imu
        self.o[K.O_HAS_LAST_POSE] = float(ob._last_pose is not None)
        init_imu, init_poses, init_meta, last_pose, last_gyro, _ = self.pre
        init_meta[:] = (len(ob._init_gyro), len(ob._init_poses))
        for i, (g, a) in enumerate(zip(ob._init_gyro, ob._init_accel, strict=True)):
            init_imu[i, 0:3], init_imu[i, 3:6] = g, a
        for i, pose in enumerate(ob._init_poses):
            init_poses[i] = _pose_row(pose)
        if ob._last_pose is not None:
            last_pose[:] = _pose_row(ob._last_pose)
        last_gyro[:] = ob._last_gyro

    def _initialisation_out(self, ob: ErrorStateObserver) -> None:
        """The ground initialisation collected by the kernel, into the observer."""
        init_imu, init_poses, init_meta, last_pose, last_gyro, _ = self.pre
        o = self.o
        ob._t_first_imu = None if math.isnan(o[K.O_T_FIRST_IMU]) else float(o[K.O_T_FIRST_IMU])
        ob._last_gyro = last_gyro.copy()
        ob._init_gyro = [row[0:3].copy() for row in init_imu[: init_meta[0]]]
        ob._init_accel = [row[3:6].copy() for row in init_imu[: init_meta[0]]]
        ob._init_poses = [_pose_sample(row) for row in init_poses[: init_meta[1]]]
        ob._last_pose = _pose_sample(last_pose) if o[K.O_HAS_LAST_POSE] > 0.0 else None

    def initialise_observer(self, k: int) -> None:
        """EV_INIT: the observer initialises (Python) with tick ``k``'s IMU sample."""
        ob = self.flight.estimator
        self._rewind()
        ob._t_last_imu = float(self.o[K.O_T_LAST_IMU])
        self._initialisation_out(ob)
        imu = self.pre[5]
        ob._initialise(
            ImuSample(stamp_s=k * self.flight.dt, accel=imu[3:6].copy(), gyro=imu[0:3].copy())
        )
        self._observer_in(ob)

    def _rewind(self) -> None:
        """Put the noise generators where the draws the kernel used leave them."""
        fl, f = self.flight, self.f
        for rng, saved, used, n in (
            (fl.imu._rng, self._imu_saved, K.F_IMU_USED, 12),
            (fl.pose._rng, self._pose_saved, K.F_POSE_USED, 6),
        ):
            rng.bit_generator.state = saved
            rng.standard_normal((int(f[used]), n))

    def sync_out(self) -> None:
        """Copy the kernel's scalars back into the Python objects (after every window)."""
        fl = self.flight
        ob = fl.estimator
        o = self.o
        ob.noise_scale = float(o[K.O_NOISE_SCALE])
        ob._t_last_imu = float(o[K.O_T_LAST_IMU])
        ob._t_last_accepted = float(o[K.O_T_LAST_ACCEPTED])
        ob._accepted, ob._rejected = int(o[K.O_ACCEPTED]), int(o[K.O_REJECTED])
        ob._stale, ob._resets = int(o[K.O_STALE]), int(o[K.O_RESETS])
        ob._consecutive_rejections = int(o[K.O_CONSECUTIVE])
        ob._last_nis, ob._nis_sum = float(o[K.O_LAST_NIS]), float(o[K.O_NIS_SUM])
        mon, m = fl.monitor, self.m
        mon.active = bool(m[K.M_ACTIVE])
        mon.cause = _CAUSES[int(m[K.M_CAUSE])]
        mon.first_cause = _CAUSES[int(m[K.M_FIRST_CAUSE])]
        mon.first_time_s = None if math.isnan(m[K.M_FIRST_T]) else float(m[K.M_FIRST_T])
        fa = m[K.M_FIRST_AFTER_FAULT]
        mon.first_after_fault_s = None if math.isnan(fa) else float(fa)
        mon.count, mon.total_s, mon._over = int(m[K.M_COUNT]), float(m[K.M_TOTAL]), int(m[K.M_OVER])
        mon._last_bad_s = float(m[K.M_LAST_BAD])
        mon._last_t = None if math.isnan(m[K.M_LAST_T]) else float(m[K.M_LAST_T])
        fl.recorder.n = int(self.log_meta[0])
        fl.min_clearance_m = float(self.f[K.F_MIN_CLEARANCE])
        fl.imu.accel_bias = self.imu_bias[0:3].copy()
        fl.imu.gyro_bias = self.imu_bias[3:6].copy()
        if not ob.initialised:
            self._initialisation_out(ob)

    def leave(self) -> tuple[State, Reference, Command, bool]:
        """Hand the flight back to the Python loop: (estimate, reference, command, airborne).

        The noise generators are put back where the consumed draws leave them, and the
        pending poses go back to the sensor.
        """
        fl = self.flight
        self.sync_out()
        f = self.f
        self._rewind()
        head, count = int(self.pending_meta[0]), int(self.pending_meta[1])
        pend = deque()
        for i in range(count):
            row = self.pending[(head + i) % K.N_PENDING]
            pend.append(_pose_sample(row))
        fl.pose._pending = pend
        return self.estimate(), self.reference(), self.command(), bool(f[K.F_AIRBORNE])

    # ------------------------------------------------------------------ the windows
    def estimate(self) -> State:
        """The estimate of the last control tick (Python's ``estimator.estimate()``)."""
        e = self.est
        return State(e[0:3].copy(), e[3:6].copy(), e[6:10].copy(), e[10:13].copy(), e[13:16].copy())

    def reference(self) -> Reference:
        """The reference of the last control tick."""
        r = self.ref
        return Reference(
            r[0:3].copy(),
            r[3:6].copy(),
            r[6:9].copy(),
            r[9:12].copy(),
            r[12:15].copy(),
            yaw=float(r[15]),
            yaw_rate=float(r[16]),
        )

    def command(self) -> Command:
        """The command of the last control tick."""
        return command_of(self.cmd, ActuatorMode.THROTTLES)

    def _reference_table(self, k: int, last: int) -> np.ndarray:
        """The reference of every control tick in [k, last] (k a control tick), rows of 17."""
        ctrl = int(self.every[2])
        dt = self.flight.dt
        source = self.flight.reference
        ticks = range(k, last + 1, ctrl)
        table = np.empty((len(ticks), 17))
        mission = mission_parameters(_full_speed(source))
        if mission is not None:  # a hover or track mission: compiled, the same bits
            track, par, start = mission
            mission_table(track, par, start, np.arange(k, last + 1, ctrl) * dt, table)
            return table
        if hasattr(source, "reference_rows"):  # the planner: rows without Reference objects
            source.reference_rows(np.arange(k, last + 1, ctrl) * dt, table)
            return table
        for row, tick in zip(table, ticks, strict=True):
            r = source.reference(tick * dt)
            row[0:3] = r.position
            row[3:6] = r.velocity
            row[6:9] = r.acceleration
            row[9:12] = r.jerk
            row[12:15] = r.snap
            row[15] = r.yaw
            row[16] = r.yaw_rate
        return table

    def window(self, k: int, phase: int, k_stop: int, log_extra: np.ndarray | None) -> int:
        """Fly from tick ``k`` (from its ``phase``) to the sense phase of ``k_stop``.

        ``k_stop`` > n_ticks: to the flight's end. Returns the kernel's EV_* code.
        """
        fl = self.flight
        n = fl.n_ticks
        imu_every, pose_every = int(self.every[0]), int(self.every[1])
        last = min(k_stop, n)
        imu_first = k if phase == K.PHASE_TOP else k + 1
        pose_first = k if phase <= K.PHASE_AFTER_IMU else k + 1
        imu_rng, pose_rng = fl.imu._rng, fl.pose._rng
        self._imu_saved = imu_rng.bit_generator.state
        self._pose_saved = pose_rng.bit_generator.state
        imu_noise = imu_rng.standard_normal((_count(imu_every, imu_first, last), 12))
        pose_noise = pose_rng.standard_normal((_count(pose_every, pose_first, last), 6))
        ref_table = self._reference_table(k, min(k_stop - 1, n))
        if log_extra is not None:
            self.log_extra[:] = log_extra
        f = self.f
        f[K.F_IMU_USED] = f[K.F_POSE_USED] = 0.0
        f[K.F_REACT_T] = np.nan
        self.log_meta[0] = fl.recorder.n
        fl.recorder.reserve(_count(int(self.every[3]), k, n) + 1)
        plant = fl.plant
        return K.fly_ticks(
            k, phase, k_stop, n, fl.dt, self.every,
            plant.x, plant._args, plant._work, plant.acceleration,
            *self.dist,
            imu_noise, self.imu_par, self.imu_bias,
            pose_noise, self.pose_par, self.pending, self.pending_meta,
            self.obs, self.o, self.op,
            self.kind, self.c, fl.controller.loop_state(), self.scal, self.gains,
            ref_table, k,
            fl.recorder.buffer, self.log_meta, self.log_extra, self.log_consts, self.truth_b,
            self.in_world, self.lo, self.hi, fl.truth.body.radius_m, self.goal,
            fl.scenario.planner.goal_radius_m, self.geometry, self.limit,
            self.mission_airborne, self.m, self.mp, f, self.signals, self.pre,
        )  # fmt: skip
