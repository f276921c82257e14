"""The standalone flight controller: position loop -> flatness -> attitude -> mixer.

:class:`FlightController` is built from *nominal* vehicle parameters only and has no
dependency on tubefly's simulator: feed it time, an estimated state, a reference (flat
outputs) and optionally an IMU sample, and it returns the command for the vehicle's
actuator (:class:`~tubefly.types.ActuatorMode`: throttles, rotor thrusts or a wrench),
with the thrust-gain estimate of an adaptive position loop applied in every mode.
Units SI, frames and quaternion convention as in :mod:`tubefly.types` (world z up, body
z along thrust, Hamilton scalar-first ``[w, x, y, z]`` body -> world); conversions to
other conventions are in :mod:`tubefly.conventions`.

Inputs are checked at this boundary (:func:`checked_state`, :func:`checked_reference`):
lists and integers are welcome (coerced to float64 arrays), a wrong shape or a non-unit
quaternion is refused with :class:`ControllerInputError`, and so is time that does not
increase. Non-finite values are let through: they make a NaN command, never a hidden one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba.core.errors import TypingError

from tubefly.control.attitude import attitude_sliding_control
from tubefly.control.casc import CascPositionLoop
from tubefly.control.flatness import flat_attitude
from tubefly.control.kernel import (
    C_ACCEL,
    C_IDLE_POS,
    C_IDLE_SET,
    C_K_HAT,
    C_LAST_T,
    C_MOVING,
    C_OMEGA,
    C_Q_D,
    C_QUAT,
    C_S_ATT,
    C_THRUST_ACC,
    C_W_D,
    KIND_CASC,
    KIND_PID,
    N_CMD,
    N_SCALARS,
    command_of,
    new_controller_state,
    stack_step,
)
from tubefly.control.mixer import allocation_matrix, commanded_wrench, mix
from tubefly.control.pid import PidGains, pid_position
from tubefly.control.se3 import geometric_attitude_control
from tubefly.errors import ConfigError
from tubefly.params import NominalVehicle
from tubefly.rotation import quat_to_rotmat, rotate
from tubefly.types import GRAVITY_MPS2, ActuatorMode, Command, ImuSample, Reference, State

QUAT_NORM_TOLERANCE = 1e-3
"""Largest accepted | |q| - 1 | of an input quaternion."""


class ControllerInputError(ValueError):
    """An input of :meth:`FlightController.update` is refused (shape, quaternion, time).

    The message is one line that names the input and says what is expected.
    """


@dataclass(frozen=True)
class AttitudeGains:
    """Sliding attitude loop, per body axis (roll, pitch, yaw). Not in paper.

    Validated (and coerced from lists or one number) by ``make_flight_controller``.

    lam: Lambda_a, 1/s; gain: K_a, rad/s^2; phi: Phi_a, rad/s. Small-error closed-loop
    poles at -lam and -gain/phi: roll and pitch at 15 and 18 rad/s, yaw at 4 and 8 rad/s.
    The outer loops' poles are slower: CASC at lambda = 3 and K/Phi at most 10 rad/s
    horizontally (``CascGains.bandwidth_max_radps``: Phi grows when the budget's K would
    make it faster), the default PID near 2.2 rad/s (Kp 6, Kd 4.5), the matched PID at 3
    and 10 rad/s; so the inner loop is 1.8x faster than the fastest outer pole and 5x
    faster than lambda, while staying well below the ESC's 40 rad/s (time constant
    25 ms). Measured on world 1 (paper mismatch, both winds): with roll and pitch at
    15/30 rad/s (gain 150), 30 rad/s so close to the ESC's pole, the loop fell into a
    limit cycle at about 8 Hz with the mixer saturating (rates near 15 rad/s) in the
    hard stops of 9 of 100 flights, 8 of which left the tube; with gain 90 (18 rad/s)
    those 9 flights held it (tube ratio <= 0.55). World-1 flights with CASC's layer at
    24 rad/s lost attitude control; at 14 rad/s they did in aggressive stops with low
    collective thrust (the mixer saturating).
    """

    lam: np.ndarray = field(
        default_factory=lambda: np.array([15.0, 15.0, 4.0]), metadata={"gt": 0.0}
    )
    gain: np.ndarray = field(
        default_factory=lambda: np.array([90.0, 90.0, 16.0]), metadata={"gt": 0.0}
    )
    phi: np.ndarray = field(default_factory=lambda: np.array([5.0, 5.0, 2.0]), metadata={"gt": 0.0})

    def check(self, prefix: str = "gains.attitude") -> None:
        """No combination of valid values is refused."""

    def fastest_pole_radps(self) -> tuple[str, float]:
        """(name, rad/s) of the fastest small-error pole: Lambda_a or K_a/Phi_a."""
        poles = {"lam": float(np.max(self.lam)), "gain/phi": float(np.max(self.gain / self.phi))}
        name = max(poles, key=poles.__getitem__)
        return name, poles[name]


@dataclass(frozen=True)
class FlightGains:
    """Every gain and assumption of a flight controller, typed.

    position: the position loop's gains (``CascGains``, ``PidGains`` or ``Se3Gains``, the
    one of the controller's kind; None: its defaults).  attitude: the sliding attitude
    loop's (None: defaults; SE(3) brings its own, set in ``Se3Gains``).
    acceleration_filter_s: time constant, s, of the low-pass on the finite difference of
    velocity that stands in for a missing ``State.acceleration`` (not in paper; 0: the
    plain difference, which CASC's prediction filter then smooths together with its
    input, keeping the prediction model exact).  min_thrust_ratio: the collective thrust
    never drops below this share of the nominal weight (not in paper; PX4's MPC_THR_MIN
    plays the same part): 0.3, so that the mixer keeps room for the moments when a
    position loop asks for less (with zero thrust the attitude is lost, and with it every
    axis; world-1 flights lost the tube that way when CASC's vertical K, near the layer's
    edge, asked for a downward acceleration beyond free fall). 0: no floor.
    """

    position: Any = None
    attitude: AttitudeGains | None = None
    acceleration_filter_s: float = 0.0
    min_thrust_ratio: float = 0.3


class PositionLoop(Protocol):
    """Contract of a position loop (CASC, PID, SE(3)).

    ``step`` returns the desired specific thrust a (3,) m/s^2 in W with its first two
    time derivatives (feedforward for the attitude's rate and angular acceleration), and
    the thrust map it currently believes: k_hat, N per unit command per rotor (the
    command of ``NominalVehicle.command_map``; ``thrust_per_command_N`` is its nominal
    value). ``dt_s`` is > 0 except on the first call after construction or ``reset``
    (0). ``bound_m`` is the per-axis tracking-error bound Phi/lambda it guarantees (None
    if it has no tube); ``set_phi`` accepts a new boundary-layer thickness at run time;
    ``reset`` returns it to its state at construction.
    """

    name: str
    thrust_per_command_N: float

    def step(
        self, t_s: float, est: State, ref: Reference, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(a, a_dot, a_ddot, k_hat) for the estimated state and the reference."""

    def bound_m(self) -> np.ndarray | None:
        """Per-axis tracking-error bound, m, or None."""

    def set_phi(self, phi: np.ndarray) -> None:
        """Set the boundary-layer thickness (per axis)."""

    def reset(self) -> None:
        """Back to the state at construction (estimates, integrators, filters)."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Named internal signals to log; names end with their unit."""


class PidPositionLoop:
    """The paper's PID baseline: nominal thrust map, no drag model, no tube."""

    def __init__(
        self,
        nominal: NominalVehicle,
        gains: PidGains | None = None,
        name: str = "pid",
        *,
        thrust_per_command_N: float | None = None,
    ) -> None:
        self.name = name
        self.gains = gains or PidGains()
        if thrust_per_command_N is None:
            thrust_per_command_N = nominal.command_map("throttles")[0]
        self.thrust_per_command_N = float(thrust_per_command_N)
        self.k_hat = self.thrust_per_command_N
        self.integral = np.zeros(3)

    def reset(self) -> None:
        """Integrator back to zero."""
        self.integral = np.zeros(3)

    def step(
        self, t_s: float, est: State, ref: Reference, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Desired specific thrust from position and velocity error."""
        g = self.gains
        a, self.integral = pid_position(
            est.position,
            est.velocity,
            ref.position,
            ref.velocity,
            ref.acceleration,
            self.integral,
            dt_s,
            g.kp,
            g.kd,
            g.ki,
            g.integral_accel_limit_mps2,
        )
        return a, ref.jerk, ref.snap, self.k_hat

    def bound_m(self) -> np.ndarray | None:
        """PID has no tube."""
        return None

    def set_phi(self, phi: np.ndarray) -> None:
        """PID has no boundary layer: ignored."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The integrator state."""
        return {"pid_integral_m_s": self.integral.copy()}


_F64 = np.dtype(np.float64)
_ZERO3 = np.zeros(3)


def _vector(name: str, value: Any, n: int) -> np.ndarray:
    """``value`` as a float64 array of shape (n,), or a one-line ControllerInputError."""
    if (
        type(value) is np.ndarray
        and value.dtype is _F64
        and value.shape == (n,)
        and value.flags.c_contiguous
    ):
        return value  # already right: no copy
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ControllerInputError(
            f"{name}: expected {n} numbers (got {type(value).__name__} {value!r:.60})"
        ) from None
    if arr.shape != (n,):
        raise ControllerInputError(
            f"{name}: expected shape ({n},) (got shape {arr.shape}: {value!r:.60})"
        )
    return arr


def _scalar(name: str, value: Any) -> float:
    """``value`` as a float, or a one-line ControllerInputError."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ControllerInputError(
            f"{name}: expected a number (got {type(value).__name__} {value!r:.60})"
        ) from None


def checked_quaternion(name: str, value: Any) -> np.ndarray:
    """A (4,) float64 unit quaternion, Hamilton, scalar first ``[w, x, y, z]``.

    Refused (:class:`ControllerInputError`) if its norm is off 1 by more than
    ``QUAT_NORM_TOLERANCE``; not renormalised (a NaN quaternion passes, to be seen).
    """
    q = _vector(name, value, 4)
    norm = math.sqrt(float(q @ q))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise ControllerInputError(
            f"{name}: not a unit quaternion (norm {norm:.6g}); tubefly takes Hamilton "
            "quaternions, scalar first [w, x, y, z], body -> world (convert a scalar-last "
            "[x, y, z, w] one with tubefly.conventions.xyzw_to_wxyz)"
        )
    return q


def checked_state(est: State) -> State:
    """The state with every field a float64 array of its shape (acceleration may be None).

    position, velocity, omega (3,); quat (4,) unit, scalar first. Raises
    :class:`ControllerInputError` with the field's name.
    """
    if not isinstance(est, State):
        raise ControllerInputError(
            f"state: expected a tubefly.types.State (got {type(est).__name__})"
        )
    acc = est.acceleration
    p = _vector("state.position", est.position, 3)
    v = _vector("state.velocity", est.velocity, 3)
    q = checked_quaternion("state.quat", est.quat)
    w = _vector("state.omega", est.omega, 3)
    a = None if acc is None else _vector("state.acceleration", acc, 3)
    if p is est.position and v is est.velocity and q is est.quat and w is est.omega and a is acc:
        return est
    return State(position=p, velocity=v, quat=q, omega=w, acceleration=a)


def checked_reference(ref: Reference) -> Reference:
    """The reference with (3,) float64 arrays and float yaw, yaw rate (one-line errors)."""
    if not isinstance(ref, Reference):
        raise ControllerInputError(
            f"reference: expected a tubefly.types.Reference (got {type(ref).__name__})"
        )
    fields = (
        _vector("reference.position", ref.position, 3),
        _vector("reference.velocity", ref.velocity, 3),
        _vector("reference.acceleration", ref.acceleration, 3),
        _vector("reference.jerk", ref.jerk, 3),
        _vector("reference.snap", ref.snap, 3),
    )
    yaw, yaw_rate = ref.yaw, ref.yaw_rate
    if type(yaw) is not float or type(yaw_rate) is not float:
        yaw, yaw_rate = _scalar("reference.yaw", yaw), _scalar("reference.yaw_rate", yaw_rate)
    given = (ref.position, ref.velocity, ref.acceleration, ref.jerk, ref.snap)
    if all(a is b for a, b in zip(fields, given, strict=True)) and yaw is ref.yaw:
        if yaw_rate is ref.yaw_rate:
            return ref
    return Reference(*fields, yaw=yaw, yaw_rate=yaw_rate)


class AccelerationEstimate:
    """Linear acceleration (3,) m/s^2, W, from successive velocities (not in paper).

    A finite difference ``(v_k - v_{k-1}) / dt`` through a first-order low-pass of time
    constant ``filter_s`` (0: none). Zero until two velocities have been seen.
    """

    def __init__(self, filter_s: float = 0.0) -> None:
        self.filter_s = float(filter_s)
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next estimate is zero."""
        self._v_prev: np.ndarray | None = None
        self._a = np.zeros(3)

    def update(self, velocity: np.ndarray, dt_s: float) -> np.ndarray:
        """The estimate after the velocity (3,) m/s, W, measured dt_s (> 0) after the last."""
        if self._v_prev is not None and dt_s > 0.0:
            raw = (velocity - self._v_prev) / dt_s
            self._a = self._a + (dt_s / (self.filter_s + dt_s)) * (raw - self._a)
        self._v_prev = velocity.copy()
        return self._a.copy()

    def observe(self, velocity: np.ndarray) -> None:
        """Remember a velocity (3,) m/s without estimating (the acceleration was given)."""
        self._v_prev = velocity.copy()


class FlightController:
    """Position loop + attitude loop + mixer, from nominal parameters only.

    The attitude loop is the quaternion sliding controller, except for a position loop
    whose ``attitude_law`` is ``"geometric"`` (SE(3)), which flies Lee et al.'s own.

    ``update(t, est, ref, imu)`` returns a :class:`Command` for the actuator ``output``;
    call it at about ``rate_hz`` (the loops integrate with the measured time step; the
    rate only checks the gains, see ``make_flight_controller``). Time must increase from
    call to call: a repeated or earlier time is refused with
    :class:`ControllerInputError` (after an environment reset, call :meth:`reset`).
    ``idle_until_motion`` (default False; the simulator sets it): landed on the ground
    before take-off, the motors idle (zero command) and nothing is integrated until the
    reference first moves (leaves the first call's position or has a velocity); the first
    step after that starts the loops as a first call does. This keeps the ground contact,
    which no loop models, out of the estimates and the sliding variable while waiting.
    When ``est.acceleration`` is None the acceleration CASC needs is estimated inside
    (:class:`AccelerationEstimate`, a finite difference of the velocity).

    Which quantity adapts: the position loop's estimate of the thrust gain b (CASC's
    b^-1, one scalar). The mixer divides the physical rotor forces it wants by the
    estimated map k_hat = k_nominal * b_hat / b_nominal, so every command (throttles,
    rotor thrusts, the wrench's thrust and moments) is the physical need scaled by
    b_inv_hat / b_inv_nominal: what must be asked of a vehicle whose real gain is b.
    """

    def __init__(
        self,
        nominal: NominalVehicle,
        position_loop: PositionLoop,
        attitude_gains: AttitudeGains | None = None,
        *,
        output: ActuatorMode | str = ActuatorMode.THROTTLES,
        rate_hz: float = 500.0,
        acceleration_filter_s: float = 0.0,
        idle_until_motion: bool = False,
        min_thrust_ratio: float = 0.0,
    ) -> None:
        self.nominal = nominal
        self.idle_until_motion = bool(idle_until_motion)
        self.position_loop = position_loop
        self.attitude_gains = attitude_gains or AttitudeGains()
        try:
            self.output = ActuatorMode(output)
        except ValueError:
            allowed = ", ".join(m.value for m in ActuatorMode)
            raise ConfigError(
                f"output: unknown actuator mode {output!r} (allowed: {allowed})"
            ) from None
        self.rate_hz = float(rate_hz)
        self._k_nominal, self._u_max = nominal.command_map(self.output.value)
        loop_k = getattr(position_loop, "thrust_per_command_N", None)
        if loop_k is not None and loop_k != self._k_nominal:
            raise ConfigError(
                f"output: the position loop was built for {loop_k:g} N per unit command, "
                f"output {self.output.value!r} uses {self._k_nominal:g} (build both with "
                "make_flight_controller)"
            )
        self._alloc = allocation_matrix(nominal.arm_length_m, nominal.yaw_torque_coefficient_m)
        self._alloc_inv = np.linalg.inv(self._alloc)
        self._inertia = nominal.inertia.copy()
        self._acceleration = AccelerationEstimate(acceleration_filter_s)
        self._thrust_min_N = float(min_thrust_ratio) * nominal.mass_kg * GRAVITY_MPS2
        self._note_applied = getattr(position_loop, "note_applied", None)
        # Lee et al.'s SE(3) controller brings its own attitude law; the others share ours
        if getattr(position_loop, "attitude_law", "sliding") == "geometric":
            self._geometric = (position_loop.k_R, position_loop.k_W)
        else:
            self._geometric = None
        self._acceleration_filter_s = float(acceleration_filter_s)
        self._kind, self._gains, self._scal = self._compiled_parts()
        self._ref_vec = np.zeros(17)
        self._cmd = np.zeros(N_CMD)
        self._reset_own_state()

    def _compiled_parts(self) -> tuple[int | None, tuple, np.ndarray]:
        """(kind, gains, scalars) of :func:`~tubefly.control.kernel.stack_step`.

        kind None: a position loop the compiled step does not fly (SE(3), or one of the
        caller's own); its update then runs :meth:`_step` in Python.
        """
        loop = self.position_loop
        kind: int | None = None
        if self._geometric is None and type(loop) is CascPositionLoop:
            kind = KIND_CASC
        elif self._geometric is None and type(loop) is PidPositionLoop:
            kind = KIND_PID
        z3 = np.zeros(3)
        scal = np.zeros(N_SCALARS)
        scal[:7] = (
            self.nominal.mass_kg,
            self._thrust_min_N,
            self._k_nominal,
            self._u_max,
            self._acceleration_filter_s,
            float(self.idle_until_motion),
            float(self.output is ActuatorMode.THROTTLES),
        )
        if kind is None:
            return None, (), scal
        casc: tuple[np.ndarray, ...] = (z3, z3, z3, np.zeros(5), np.zeros(4), np.zeros(2))
        casc = (*casc, np.zeros(12))
        pid = (z3, z3, z3)
        if kind == KIND_CASC:
            casc = (
                loop._lam,
                loop._K,
                loop.drag_nominal,
                loop._rates,
                loop._limits,
                loop._filters,
                loop._budget,
            )
            scal[8] = loop.mass
        else:
            g = loop.gains
            pid = tuple(np.ascontiguousarray(x, dtype=float) for x in (g.kp, g.kd, g.ki))
            scal[7] = loop.thrust_per_command_N
            scal[9] = g.integral_accel_limit_mps2
        a = self.attitude_gains
        att = tuple(np.ascontiguousarray(x, dtype=float) for x in (a.lam, a.gain, a.phi))
        gains = (*casc, *pid, *att, self._inertia, self._alloc, self._alloc_inv)
        return kind, gains, scal

    def compiled_step(self) -> tuple[int, tuple, np.ndarray, np.ndarray] | None:
        """(kind, gains, scalars, state) for a caller of ``stack_step``; None: Python only.

        The simulator's compiled loop steps this controller with them (the controller's
        state vector is updated in place, so the controller stays the one object).
        """
        if self._kind is None or "step" in vars(self.position_loop):
            return None  # not ours, or its step replaced on the instance (tests do)
        return self._kind, self._gains, self._scal, self._c

    def loop_state(self) -> np.ndarray:
        """The position loop's state vector the compiled step updates in place."""
        loop = self.position_loop
        return loop.state if self._kind == KIND_CASC else loop.integral

    def _reset_own_state(self) -> None:
        # one flat vector (kernel.C_*): the compiled step updates it in place
        self._c = new_controller_state()
        self._c[C_MOVING] = float(not self.idle_until_motion)

    @property
    def _last_t(self) -> float | None:
        t = float(self._c[C_LAST_T])
        return None if math.isnan(t) else t

    @property
    def _moving(self) -> bool:
        return bool(self._c[C_MOVING] > 0.0)

    @property
    def last_thrust_per_throttle(self) -> float:
        """Thrust map of the last step, N per unit command per rotor (NaN before it)."""
        return float(self._c[C_K_HAT])

    @property
    def last_attitude_sliding(self) -> np.ndarray:
        """The attitude loop's sliding variable of the last step, (3,) rad/s, B."""
        return self._c[C_S_ATT].copy()

    @property
    def last_quat_desired(self) -> np.ndarray:
        """The desired attitude of the last step, (4,), B -> W."""
        return self._c[C_Q_D].copy()

    @property
    def last_omega_desired(self) -> np.ndarray:
        """The desired body rate of the last step, (3,) rad/s."""
        return self._c[C_W_D].copy()

    @property
    def last_acceleration(self) -> np.ndarray:
        """The acceleration the last step used, (3,) m/s^2, W."""
        return self._c[C_ACCEL].copy()

    @property
    def last_specific_thrust(self) -> np.ndarray:
        """The desired specific thrust of the last step, (3,) m/s^2, W."""
        return self._c[C_THRUST_ACC].copy()

    @property
    def name(self) -> str:
        """Name of the position loop."""
        return self.position_loop.name

    @property
    def period_s(self) -> float:
        """The control period the gains were checked for, s (1 / rate_hz)."""
        return 1.0 / self.rate_hz

    def reset(self) -> None:
        """Back to the state at construction.

        Estimates, integrators, filters, the Phi asked for by ``set_phi``, the
        acceleration estimate and the clock all restart.

        After ``reset`` the same inputs give the same commands as a fresh controller.
        """
        self.position_loop.reset()
        self._acceleration.reset()
        self._reset_own_state()

    def _checked_time(self, t_s: float) -> float:
        t = _scalar("t_s", t_s)
        if not math.isfinite(t):
            raise ControllerInputError(f"t_s: time must be finite (got {t!r})")
        last = self._last_t
        if last is not None and not t > last:
            raise ControllerInputError(
                f"t_s: time {t!r} s does not come after the previous call's {last!r} s "
                "(time must increase; after an environment reset, call reset())"
            )
        return t

    def update(
        self, t_s: float, est: State, ref: Reference, imu: ImuSample | None = None
    ) -> Command:
        """One control step: the command for the estimated state and the reference.

        t_s: s, strictly after the previous call's.  est: the state estimate (lists and
        ints welcome; quaternion scalar first, unit within 1e-3; acceleration optional).
        ref: the flat outputs.  imu: unused (accepted for estimators that pass it).
        """
        t = self._checked_time(t_s)
        est = checked_state(est)
        ref = checked_reference(ref)
        if self._kind is not None and "step" not in vars(self.position_loop):
            return self._compiled_update(t, est, ref)
        if not self._moving and not self._reference_moved(ref):
            self._c[C_LAST_T] = t
            return self._idle_command()
        dt = 0.0 if self._last_t is None or not self._moving else t - self._last_t
        self._c[C_MOVING] = 1.0
        self._c[C_LAST_T] = t
        if est.acceleration is None:
            acc_estimate = self._acceleration.update(est.velocity, dt)
            est = State(est.position, est.velocity, est.quat, est.omega, acc_estimate)
        else:
            self._acceleration.observe(est.velocity)
        try:
            return self._step(t, est, ref, dt)
        except TypingError as err:  # inputs are checked above: this is a bug, say so briefly
            first = str(err).strip().splitlines()[0]
            raise ControllerInputError(
                f"FlightController.update: the compiled core refused an input ({first})"
            ) from None

    def _compiled_update(self, t: float, est: State, ref: Reference) -> Command:
        """The update through the compiled step (CASC and PID)."""
        r = self._ref_vec
        r[0:3] = ref.position
        r[3:6] = ref.velocity
        r[6:9] = ref.acceleration
        r[9:12] = ref.jerk
        r[12:15] = ref.snap
        r[15] = ref.yaw
        r[16] = ref.yaw_rate
        acc = est.acceleration
        cmd = self._cmd
        try:
            stack_step(
                self._kind,
                self._c,
                self.loop_state(),
                t,
                est.position,
                est.velocity,
                est.quat,
                est.omega,
                _ZERO3 if acc is None else acc,
                acc is not None,
                r,
                self._scal,
                self._gains,
                cmd,
            )
        except TypingError as err:  # inputs are checked: this is a bug, say so briefly
            first = str(err).strip().splitlines()[0]
            raise ControllerInputError(
                f"FlightController.update: the compiled core refused an input ({first})"
            ) from None
        return command_of(cmd, self.output)

    def _reference_moved(self, ref: Reference) -> bool:
        """Whether the reference has left the one of the first call, or has a velocity."""
        c = self._c
        if c[C_IDLE_SET] == 0.0:
            c[C_IDLE_POS] = ref.position
            c[C_IDLE_SET] = 1.0
        return bool(
            np.abs(ref.position - c[C_IDLE_POS]).max() > 1e-6 or np.abs(ref.velocity).max() > 1e-6
        )

    def _idle_command(self) -> Command:
        """Motors at idle (zero command), nothing integrated: landed, before take-off."""
        zeros = np.zeros(4)
        return Command(
            throttles=zeros if self.output is ActuatorMode.THROTTLES else np.full(4, np.nan),
            thrust_N=0.0,
            moment_Nm=np.zeros(3),
            rotor_thrusts_N=zeros,
            output=self.output,
            thrust_desired_N=0.0,
            moment_desired_Nm=np.zeros(3),
        )

    def _step(self, t: float, est: State, ref: Reference, dt: float) -> Command:
        a, a_dot, a_ddot, k_hat = self.position_loop.step(t, est, ref, dt)
        q_d, w_d, alpha_d = flat_attitude(a, a_dot, a_ddot, ref.yaw, ref.yaw_rate)
        if self._geometric is not None:
            k_R, k_W = self._geometric
            moment, s_att = geometric_attitude_control(
                est.quat, est.omega, q_d, w_d, alpha_d, self._inertia, k_R, k_W
            )
        else:
            g = self.attitude_gains
            moment, s_att = attitude_sliding_control(
                est.quat, est.omega, q_d, w_d, alpha_d, self._inertia, g.lam, g.gain, g.phi
            )
        # collective thrust: the desired specific thrust projected on the body z axis
        z_body = rotate(est.quat, np.array([0.0, 0.0, 1.0]))
        thrust = max(float(np.dot(a, z_body)) * self.nominal.mass_kg, self._thrust_min_N)
        if not np.isfinite(a).all():
            thrust = float("nan")
        # rotor commands under the estimated map k_hat (the thrust-gain estimate)
        u = mix(thrust, moment, self._alloc_inv, k_hat, self._u_max)
        if self._note_applied is not None:  # the prediction error uses what was applied
            self._note_applied(0.25 * float(u[0] + u[1] + u[2] + u[3]))
        c = self._c
        c[C_S_ATT] = s_att
        c[C_Q_D] = q_d
        c[C_W_D] = w_d
        c[C_K_HAT] = k_hat
        c[C_ACCEL] = est.acceleration
        c[C_THRUST_ACC] = a
        c[C_QUAT] = est.quat
        c[C_OMEGA] = est.omega
        rotor_thrusts, thrust_cmd, moment_cmd = commanded_wrench(u, self._k_nominal, self._alloc)
        throttles = u if self.output is ActuatorMode.THROTTLES else np.full(4, np.nan)
        return Command(
            throttles=throttles,
            thrust_N=thrust_cmd,
            moment_Nm=moment_cmd,
            rotor_thrusts_N=rotor_thrusts,
            output=self.output,
            thrust_desired_N=thrust,
            moment_desired_Nm=moment,
        )

    @property
    def last_rate_command(self) -> np.ndarray:
        """Body rate (3,) rad/s, B, the attitude loop steers toward (RotorPy's cmd_w).

        Sliding law: omega_r = omega - s_a (the rate on the sliding surface s_a = 0, i.e.
        the desired rate plus 2 Lambda_a times the attitude error). SE(3): the desired
        rate in the body frame minus (k_R / k_W) e_R.
        """
        if self._geometric is None:
            return self._c[C_OMEGA] - self.last_attitude_sliding
        k_R, k_W = self._geometric
        R = quat_to_rotmat(self._c[C_QUAT].copy())
        Rd = quat_to_rotmat(self.last_quat_desired)
        return R.T @ Rd @ self.last_omega_desired - (k_R / k_W) * self.last_attitude_sliding

    @property
    def thrust_gain_ratio_hat(self) -> float:
        """Estimated true thrust gain over the nominal one (1 for a non-adaptive loop).

        0.8 once CASC has learnt a vehicle that makes 20 % less thrust than nominal; the
        commands are then 1/0.8 = 1.25 times the physical need. NaN before the first call.
        """
        return self.last_thrust_per_throttle / self._k_nominal

    def bound_m(self) -> np.ndarray | None:
        """Tracking-error bound Phi/lambda per axis (m) the position loop guarantees."""
        return self.position_loop.bound_m()

    def set_phi(self, phi: np.ndarray | float) -> None:
        """New boundary-layer thickness (m/s, one or per axis) for the position loop.

        Refused (:class:`ControllerInputError`) unless every value is finite and > 0.
        """
        if isinstance(phi, float) and math.isfinite(phi) and phi > 0.0:  # each frame
            self.position_loop.set_phi(phi)
            return
        arr = np.asarray(phi, dtype=float)
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0.0)) or arr.size not in (1, 3):
            raise ControllerInputError(
                f"phi: expected one or 3 finite values > 0, m/s (got {phi!r:.60})"
            )
        self.position_loop.set_phi(phi)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The position loop's named internal signals (names end with their unit)."""
        return self.position_loop.diagnostics()
