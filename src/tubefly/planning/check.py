"""Step 7 of the cycle: collision checking of primitives against the memory.

Batched sphere tracing (:func:`check_primitives`), the cut at unobserved space and at
the geofence (the altitude band among its walls), and the certified backup of each
primitive; RTIP.md ("Collision check against the point cloud").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tubefly.planning.candidates import segment_positions_speeds
from tubefly.planning.config import PlannerConfig
from tubefly.planning.map import PlannerMap
from tubefly.planning.memory import CloudMemory
from tubefly.planning.primitives import AxisLimits, Segments, velocity_change_segments


@dataclass(frozen=True)
class CheckResult:
    """Outcome of checking a batch of n primitives (arrays of shape (n,)).

    Attributes:
        free: no collision within the checked length.
        collision_m: travelled distance at the first collision (chord sum from the
            start, a lower bound of arc length), m; inf when free.
        clear_m: distance certified clear from the start, m (the check length when free).
        t_end_rel: relative time (s, primitive clock) up to which the primitive is
            certified clear.
        rounds: k-d tree query rounds (all candidates together).
        n_queries: points queried.
        backup_t_rel: relative time (s, primitive clock) of the latest sample at which a
            stop along the primitive (:class:`~tubefly.planning.primitives.PathStop`)
            still ends inside the certified length with ``backup_margin_m`` to spare: the
            certified backup's branch point; NaN when not even a stop from ``tau0`` fits
            (the primitive cannot be committed to).
        obstacle_t_rel: relative time of the first obstacle (buffer) violation, s; inf
            when none was found before the cut (unknown space or fence) or the end.
    """

    free: np.ndarray
    collision_m: np.ndarray
    clear_m: np.ndarray
    t_end_rel: np.ndarray
    rounds: int
    n_queries: int
    backup_t_rel: np.ndarray
    obstacle_t_rel: np.ndarray


@njit(cache=True)
def _pick_samples(sf: np.ndarray, m_f: np.ndarray, h: float, length: float) -> tuple:
    """Indices into the fine grid of samples about ``h`` (m) apart along the path.

    ``sf`` (n, M) is the travelled distance on the grid; per candidate: index 0, the
    first index past each multiple of h, up to the first index past ``length`` (or the
    grid's end). Returns ``(sel (n, N) int64, n_s (n,) int64)``, rows padded with their
    last index.
    """
    n, M = sf.shape
    sel = np.zeros((n, M), dtype=np.int64)
    n_s = np.zeros(n, dtype=np.int64)
    for c in range(n):
        k = 1
        nxt = h
        for i in range(1, m_f[c]):
            if sf[c, i] >= nxt or sf[c, i] >= length or i == m_f[c] - 1:
                sel[c, k] = i
                k += 1
                nxt = (math.floor(sf[c, i] / h) + 1.0) * h
                if sf[c, i] >= length:
                    break
        n_s[c] = k
        for i in range(k, M):
            sel[c, i] = sel[c, k - 1]
    return sel[:, : n_s.max()].copy(), n_s


@njit(cache=True)
def _trace_round(
    qc: np.ndarray,
    qi: np.ndarray,
    fq: np.ndarray,
    m_prev: int,
    ff: np.ndarray,
    sf: np.ndarray,
    bf: np.ndarray,
    tf: np.ndarray,
    sel: np.ndarray,
    n_s: np.ndarray,
    fail: np.ndarray,
    pieces: np.ndarray,
    n_pieces: int,
    spare: np.ndarray,
    win: np.ndarray,
    b: float,
    finest: float,
) -> tuple[int, int]:
    """One round of :func:`check_primitives`: absorb the last query, emit the next.

    Everything lives on the fine grid of each candidate c: ``ff`` (n, M) the distances
    known so far (NaN: not queried), ``sf`` the travelled distance, ``bf`` the cumulative
    bound of the path length, ``tf`` the time. ``fq[:m_prev]`` are the distances at the
    last queried points ``(qc, qi)``. ``fail`` (n, 4) holds the travelled distance and
    time of the first uncovered piece at the finest spacing (the collision) and of the
    first point found inside the buffer. Pending pieces are rows ``(c, ia, ib)`` of
    ``pieces`` (``spare`` is a buffer of the same shape); each had its midpoint queried
    in the last round. ``sel`` (n, N) are the fine indices of the level-0 samples,
    ``win`` = (next window start, width, last window start, last window end), in
    samples. Writes the next query into ``qc, qi``; returns ``(n_pieces, m_next)``,
    ``m_next == 0`` ending the check.
    """
    n, N = sel.shape
    cap = pieces.shape[0]
    # 1. absorb the distances; a point inside the buffer bounds the collision from above
    for r in range(m_prev):
        c, i = qc[r], qi[r]
        ff[c, i] = fq[r]
        if fq[r] < b and sf[c, i] < fail[c, 2]:
            fail[c, 2], fail[c, 3] = sf[c, i], tf[c, i]
    # 2. the halves of the bisected pieces, and 4. the level-0 pieces of the last window:
    # covered, a collision (uncovered at the finest spacing), or pending
    n_new = 0
    for k in range(n_pieces):
        c, ia, ib = pieces[k, 0], pieces[k, 1], pieces[k, 2]
        im = (ia + ib) // 2
        for side in range(2):
            a0, a1 = (ia, im) if side == 0 else (im, ib)
            if ff[c, a0] + ff[c, a1] >= 2.0 * b + (bf[c, a1] - bf[c, a0]):
                continue  # the two spheres cover the piece
            if a1 - a0 == 1 or bf[c, a1] - bf[c, a0] <= finest or n_new >= cap:
                if sf[c, a0] < fail[c, 0]:
                    fail[c, 0], fail[c, 1] = sf[c, a0], tf[c, a0]
                continue
            spare[n_new, 0], spare[n_new, 1], spare[n_new, 2] = c, a0, a1
            n_new += 1
    # 3. a start closer than b collides at once
    for c in range(n):
        if ff[c, 0] < b and fail[c, 0] > 0.0:
            fail[c, 0], fail[c, 1] = 0.0, tf[c, 0]
    lo, hi = win[2], win[3]
    for c in range(n):
        if not math.isinf(fail[c, 0]):
            continue
        for w in range(lo, min(hi, n_s[c] - 1)):
            a0, a1 = sel[c, w], sel[c, w + 1]
            if sf[c, a0] >= fail[c, 2]:
                break
            if ff[c, a0] + ff[c, a1] >= 2.0 * b + (bf[c, a1] - bf[c, a0]):
                continue
            if a1 - a0 == 1 or bf[c, a1] - bf[c, a0] <= finest or n_new >= cap:
                if sf[c, a0] < fail[c, 0]:
                    fail[c, 0], fail[c, 1] = sf[c, a0], tf[c, a0]
                break
            spare[n_new, 0], spare[n_new, 1], spare[n_new, 2] = c, a0, a1
            n_new += 1
    # 5. keep the pieces that start before their candidate's known failure and before
    # its first point inside the buffer
    n_pieces = 0
    for k in range(n_new):
        c, a0 = spare[k, 0], spare[k, 1]
        if sf[c, a0] < min(fail[c, 0], fail[c, 2]):
            pieces[n_pieces] = spare[k]
            n_pieces += 1
    # 6. emit: the next window's samples of candidates without a collision so far, and
    # the midpoints of the pending pieces
    m = 0
    lo = win[0]
    hi = min(lo + win[1], N - 1)
    for c in range(n):
        if not (math.isinf(fail[c, 0]) and math.isinf(fail[c, 2])):
            continue
        for w in range(lo, min(hi + 1, n_s[c])):
            i = sel[c, w]
            if math.isnan(ff[c, i]):
                qc[m], qi[m] = c, i
                m += 1
    win[2], win[3] = lo, hi
    win[0], win[1] = hi, 2 * win[1]
    for k in range(n_pieces):
        qc[m], qi[m] = pieces[k, 0], (pieces[k, 1] + pieces[k, 2]) // 2
        m += 1
    return n_pieces, m


def check_primitives(
    seg: Segments,
    tau0: np.ndarray,
    memory: CloudMemory | PlannerMap,
    *,
    buffer_m: float,
    length_m: float,
    config: PlannerConfig,
    observe: np.ndarray | None = None,
    fence: tuple[np.ndarray, np.ndarray] | None = None,
) -> CheckResult:
    """Check a batch of primitives against the map: batched sphere tracing.

    RTIP.md ("Checking a primitive from its start"): march along the primitive by sphere
    tracing until the travelled distance exceeds ``length_m`` (the sensor range or the
    goal distance: free) or the clearance drops below the buffer (collision). The
    distance f to the stored points is 1-Lipschitz, so the sphere of radius ``f - b``
    (b the buffer) around a path point holds no point closer than b to the obstacles.
    Sphere tracing chains such spheres one query at a time; here the chain is built for
    all candidates at once, in a few query rounds:

    1. evaluate each primitive on a fine time grid, from ``tau0`` until it has surely
       travelled ``length_m``, with grid steps of at most ``trace_min_step_m`` of path
       (at its speed bound); bound the path length of each grid step by
       ``min(v_bound dt, dt (|v_a| + |v_b|) / 2 + a_bound dt^2 / 2)`` (v_bound, a_bound:
       bounds of the primitive's speed and acceleration), and so of any piece by a sum;
    2. pick samples about h = ``trace_sample_step_m`` apart along the path, and query f
       at those of a first window (``trace_window_samples``), then of windows twice as
       long, for the candidates without a collision so far;
    3. a start closer than b collides at once; the path between two queried points a, b
       is clear when their spheres overlap along it: ``(f_a - b) + (f_b - b) >= Delta``
       (Delta the bound of its length: every point between is within ``u`` of a and
       ``Delta - u`` of b, so ``f >= (f_a + f_b - Delta) / 2 >= b``);
    4. pieces that are not covered are bisected on the grid (one query round for all of
       them, together with the next window's samples); a piece of one grid step still
       not covered is the collision, at its start (a point inside the buffer leaves its
       neighbouring pieces uncovered at every level; a piece that only grazes the
       buffer counts too).

    The first collision along each primitive (in travelled distance) decides, and
    everything before it is certified clear; pieces beyond a known collision, or beyond
    a point already found inside the buffer, are not refined. Conservative throughout:
    capped distances are lower bounds, Delta over-estimates the path length, and the
    travelled distance (sum of chords) under-estimates it. The bookkeeping of each round
    is compiled (:func:`_trace_round`); only the k-d tree queries run in Python.

    Args:
        seg: batch of n primitives, arrays ``(n, 3, S)``.
        tau0: (n,) relative time each check starts from, s (0 for new candidates, the
            time already flown for the current primitive).
        memory: the cloud memory.
        buffer_m: collision buffer b, m.
        length_m: check length, m.
        config: planner parameters (the ``trace_*`` ones, ``observed_only``).
        observe: (n,) bool, which primitives must also stay in observed space (with
            ``observed_only``; default all). A primitive adopted earlier was certified
            with what was seen then, and stays valid unless new points block it.
        fence: ``(lo, hi)`` (3,) corners of the box the path must stay in, m, W (the
            geofence, already inset by the buffer); a path is cut at its last sample
            inside, like at unobserved space, except that one starting outside may go
            on as long as it gets no further out on any axis.

    Beyond RTIP.md, the result also holds the certified backup of each primitive
    (``backup_t_rel``): the latest sample from which a jerk-limited stop along the path
    (``a_stop_mps2``, ``j_stop_mps3``) ends, ``backup_margin_m`` short of the certified
    length. Committing to a primitive is committing to that stop (``SAFETY.md``).
    """
    b = float(buffer_m)
    n = seg.t.shape[0]
    tau0 = np.asarray(tau0, dtype=float).reshape(n)
    h, finest = config.trace_sample_step_m, config.trace_min_step_m
    vb = np.sqrt(np.sum(seg.speed_bound() ** 2, axis=-1))
    ab = np.sqrt(np.sum(seg.accel_bound() ** 2, axis=-1))
    v_end = np.sqrt(np.sum(seg.v[..., -1] ** 2, axis=-1))
    # a time that surely covers length_m: the phases left, then the coast at |v_f|
    phases_left = np.maximum(seg.t[..., -1].max(axis=1) - tau0, 0.0)
    horizon = phases_left + length_m / np.maximum(v_end, 1e-9)
    horizon = np.where((vb > 1e-9) & (v_end > 1e-9), horizon, 0.0)
    m_f = np.clip(np.ceil(horizon * vb / finest).astype(np.int64) + 1, 2, config.trace_max_grid)
    M = int(m_f.max())
    grid = np.arange(M)
    dt = horizon / (m_f - 1)
    tf = tau0[:, None] + np.minimum(grid[None, :], (m_f - 1)[:, None]) * dt[:, None]
    fine = segment_positions_speeds(seg, np.repeat(np.arange(n), M), tf.reshape(-1)).reshape(
        n, M, 4
    )
    sf = np.zeros((n, M))
    np.cumsum(np.linalg.norm(np.diff(fine[:, :, :3], axis=1), axis=2), axis=1, out=sf[:, 1:])
    step = np.where(grid[None, 1:] < m_f[:, None], 1.0, 0.0) * np.minimum(
        (vb * dt)[:, None],
        0.5 * dt[:, None] * (fine[:, :-1, 3] + fine[:, 1:, 3]) + 0.5 * (ab * dt * dt)[:, None],
    )
    bf = np.zeros((n, M))
    np.cumsum(step, axis=1, out=bf[:, 1:])
    sel, n_s = _pick_samples(sf, m_f, h, float(length_m))
    rows = np.arange(n)[:, None]
    # space no view has observed is unknown, not free: cut each path at its first
    # unobserved sample (not in RTIP.md; see the module docstring)
    unknown = np.full((n, 2), np.inf)
    samples = fine[rows, sel, :3]
    obs = np.ones(sel.shape, dtype=bool)
    if config.observed_only:
        obs = memory.observed(
            samples.reshape(-1, 3),
            half_fov_rad=0.5 * math.radians(config.hfov_deg),
            range_m=config.sensor_range_m,
            near_m=config.observed_near_m,
            margin_m=config.observed_margin_fraction * b,
        ).reshape(sel.shape)
        obs[:, 0] = True
        obs |= sf[rows, sel] >= length_m  # the end sample past the check length
        if observe is not None:
            obs[~np.asarray(observe, dtype=bool)] = True
    if fence is not None:
        lo, hi = (np.asarray(x, dtype=float).reshape(1, 1, 3) for x in fence)
        out = np.maximum(np.maximum(lo - samples, samples - hi), 0.0)
        obs &= np.all(out <= out[:, :1, :] + 1e-9, axis=2)
    if config.observed_only or fence is not None:
        blind = ~obs & (np.arange(sel.shape[1])[None, :] < n_s[:, None])
        cut = np.flatnonzero(blind.any(axis=1))
        first = np.argmax(blind[cut], axis=1)
        n_s = n_s.copy()
        n_s[cut] = first
        last = sel[cut, first - 1]
        unknown[cut, 0], unknown[cut, 1] = sf[cut, last], tf[cut, last]
    gaps = np.diff(bf[rows, sel], axis=1)
    ub = b + max(float(gaps.max(initial=0.0)), finest)
    ff = np.full((n, M), np.nan)
    fail = np.full((n, 4), np.inf)  # first collision (m, s), first point inside (m, s)
    cap = 4 * n * sel.shape[1] + 16
    pieces = np.zeros((cap, 3), dtype=np.int64)
    spare = np.zeros((cap, 3), dtype=np.int64)
    qc = np.zeros(n * sel.shape[1] + cap, dtype=np.int64)
    qi = np.zeros_like(qc)
    win = np.array([0, config.trace_window_samples, 0, 0], dtype=np.int64)
    fq = np.zeros(0)
    m, n_pieces, rounds, n_queries = 0, 0, 0, 0
    while True:
        n_pieces, m = _trace_round(
            qc, qi, fq, m, ff, sf, bf, tf, sel, n_s, fail, pieces, n_pieces, spare, win,
            b, finest,
        )  # fmt: skip
        if m == 0:
            break
        fq = memory.distance(fine[qc[:m], qi[:m], :3], ub)
        rounds += 1
        n_queries += m
    # the piece ending at a point inside the buffer always fails at the finest level;
    # should rounding leave one without, the point itself bounds the collision
    late = fail[:, 2] < fail[:, 0]
    fail[late, 0], fail[late, 1] = fail[late, 2], fail[late, 3]
    obstacle_t = np.where(np.isfinite(fail[:, 0]), fail[:, 1], np.inf)
    blind = unknown[:, 0] < fail[:, 0]
    fail[blind, 0], fail[blind, 1] = unknown[blind, 0], unknown[blind, 1]
    fail_s, fail_t = fail[:, 0], fail[:, 1]
    free = ~np.isfinite(fail_s)
    t_end = np.where(free, tf[np.arange(n), sel[np.arange(n), n_s - 1]], fail_t)
    clear = np.where(free, length_m, np.minimum(fail_s, length_m))
    backup = _backup_times(fine, tf, sf, clear, t_end, config)
    return CheckResult(free, fail_s, clear, t_end, rounds, n_queries, backup, obstacle_t)


def _backup_times(
    fine: np.ndarray,
    tf: np.ndarray,
    sf: np.ndarray,
    clear: np.ndarray,
    t_end: np.ndarray,
    config: PlannerConfig,
    n_eval: int = 40,
) -> np.ndarray:
    """Latest grid time from which a stop along the path fits the certified length, s.

    At every few points of the fine grid (about ``n_eval`` per primitive): travelled
    ``s`` (chords, m) plus the jerk-limited stopping distance from the path speed and
    tangential acceleration (a central difference of the speed on the grid) plus
    ``backup_margin_m`` must not exceed the certified length, and the point must lie
    before the certified end. The latest such point before the first that fails is the
    branch, if it lies at least ``min_commit_s`` after the start. The grid is fine
    because a primitive accelerating from rest needs little room to stop in its first
    tenths of a second and much more soon after (at 6 m/s^2 and a 10 m/s^3 stop jerk
    the acceleration alone carries it 1.8 m/s further). Returns (n,) relative times,
    NaN where no branch fits.
    """
    n, M = fine.shape[:2]
    stride = max(1, -(-M // n_eval))
    idx = np.arange(0, M, stride)
    speed = fine[:, :, 3]
    dt = np.maximum(np.diff(tf, axis=1), 1e-9)
    du = np.zeros_like(speed)
    if M > 2:
        du[:, 1:-1] = (speed[:, 2:] - speed[:, :-2]) / (dt[:, 1:] + dt[:, :-1])
        du[:, -1] = du[:, -2]
    du[:, 0] = (speed[:, 1] - speed[:, 0]) / dt[:, 0]
    u_k, a_k = speed[:, idx], du[:, idx]
    limits = AxisLimits(j_max=config.j_stop_mps3, a_max=config.a_stop_mps2)
    d_stop = velocity_change_segments(
        np.zeros(u_k.size), u_k.reshape(-1), a_k.reshape(-1), np.zeros(u_k.size), limits=limits
    ).p[:, -1]
    d_stop = np.maximum(d_stop.reshape(u_k.shape), 0.0)
    t_k = tf[:, idx]
    fits = (sf[:, idx] + d_stop + config.backup_margin_m <= clear[:, None] + 1e-9) & (
        t_k <= t_end[:, None] + 1e-9
    )
    # the latest fitting point before the first one that does not fit
    first_bad = np.where(fits.all(axis=1), fits.shape[1], np.argmin(fits, axis=1))
    out = np.full(n, np.nan)
    ok = first_bad > 0
    out[ok] = t_k[np.flatnonzero(ok), first_bad[ok] - 1]
    # a branch sooner than min_commit_s after the start commits to nothing but a twitch
    out[out - tf[:, 0] < config.min_commit_s - 1e-9] = np.nan
    return out
