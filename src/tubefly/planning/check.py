"""Step 7 of the cycle: collision checking of primitives against the memory.

Batched sphere tracing (:func:`check_primitives`), the cut at unobserved space and at
the geofence (the altitude band among its walls), and the certified backup of each
primitive; RTIP.md ("Collision check against the point cloud").

Speed: the whole check of a batch is compiled, in the kernels below (the fine grid,
the samples, the observed-space and fence cuts, the query rounds, the backups). With the
persistent map (and its newest cloud alone) the distances are compiled too
(:mod:`tubefly.planning.pointgrid`), so a check is one call; with R-TIP's four-cloud
memory the rounds' k-d tree queries run in Python between compiled rounds. Every kernel
repeats the operations of the array code it replaced, in the same order, so the results
are the same bits (``tests/unit/test_planner_kernels.py`` holds that code and checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tubefly.arrays import copy_into
from tubefly.planning.config import PlannerConfig
from tubefly.planning.map import PlannerMap, seen_point
from tubefly.planning.memory import CloudMemory
from tubefly.planning.pointgrid import capped_distance, nearest_sq
from tubefly.planning.primitives import Segments, position_speed_into, stop_distance_nb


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
        rounds: distance query rounds (all candidates together).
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
            copy_into(pieces[n_pieces], spare[k])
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


_BACKUP_EVALS = 40
"""About how many points of each primitive's fine grid the backup scan tests."""


# ------------------------------------------------------------------ compiled pieces
@njit(cache=True)
def _prepare(
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    tau0: np.ndarray,
    length: float,
    h: float,
    finest: float,
    max_grid: int,
) -> tuple:
    """Steps 1-2 of :func:`check_primitives`: the fine grid and the level-0 samples.

    Returns ``(fine (n, M, 4), tf (n, M), sf (n, M), bf (n, M), sel (n, N), n_s (n,))``:
    positions and speed, times, travelled distance (chords) and the bound of the path
    length on the grid; the samples' fine indices and counts.
    """
    n, _, n_seg = t.shape
    vb = np.empty(n)
    ab = np.empty(n)
    horizon = np.empty(n)
    m_f = np.empty(n, dtype=np.int64)
    for c in range(n):
        sv = 0.0
        sa = 0.0
        se = 0.0
        t_last = -np.inf
        for i in range(3):
            # the speed bound of the axis: segment starts and interior extremes
            vmax = 0.0
            amax = 0.0
            for k in range(n_seg):
                vmax = max(vmax, abs(v[c, i, k]))
                amax = max(amax, abs(a[c, i, k]))
            interior = 0.0
            for k in range(n_seg - 1):
                jj = j[c, i, k]
                tau = -a[c, i, k] / (1.0 if jj == 0.0 else jj)
                if jj != 0.0 and tau > 0.0 and tau < t[c, i, k + 1] - t[c, i, k]:
                    interior = max(interior, abs(v[c, i, k] + 0.5 * a[c, i, k] * tau))
            sb = max(vmax, interior)
            sv += sb * sb
            sa += amax * amax
            se += v[c, i, n_seg - 1] * v[c, i, n_seg - 1]
            t_last = max(t_last, t[c, i, n_seg - 1])
        vb[c] = math.sqrt(sv)
        ab[c] = math.sqrt(sa)
        v_end = math.sqrt(se)
        # a time that surely covers length: the phases left, then the coast at |v_f|
        hz = max(t_last - tau0[c], 0.0) + length / max(v_end, 1e-9)
        horizon[c] = hz if (vb[c] > 1e-9 and v_end > 1e-9) else 0.0
        m_f[c] = min(max(np.int64(math.ceil(horizon[c] * vb[c] / finest)) + 1, 2), max_grid)
    M = m_f.max()
    dt = np.empty(n)
    tf = np.empty((n, M))
    for c in range(n):
        dt[c] = horizon[c] / (m_f[c] - 1)
        for g in range(M):
            tf[c, g] = tau0[c] + float(min(g, m_f[c] - 1)) * dt[c]
    # The grid is evaluated only as far as it is read: to its first point past length
    # (the last sample, _pick_samples), then _backup_times' stride and one more (its
    # first point past the certified end ends its scan, whatever the values there;
    # its central difference reads one beyond). Further points repeat the last one.
    reach = max(1, -(-M // _BACKUP_EVALS)) + 2
    fine = np.empty((n, M, 4))
    flat = fine.reshape(n * M, 4)  # one row per grid point
    sf = np.zeros((n, M))
    bf = np.zeros((n, M))
    for c in range(n):
        g_end = M
        for g in range(M):
            if g >= g_end:
                for q in range(4):  # (not copy_into: a call per point costs here)
                    flat[c * M + g, q] = flat[c * M + g - 1, q]
                sf[c, g], bf[c, g] = sf[c, g - 1], bf[c, g - 1]
                continue
            position_speed_into(t, p, v, a, j, c, tf[c, g], flat, c * M + g)
            if g == 0:
                continue
            dx = fine[c, g, 0] - fine[c, g - 1, 0]
            dy = fine[c, g, 1] - fine[c, g - 1, 1]
            dz = fine[c, g, 2] - fine[c, g - 1, 2]
            sf[c, g] = sf[c, g - 1] + math.sqrt(dx * dx + dy * dy + dz * dz)
            w = 1.0 if g < m_f[c] else 0.0
            step = min(
                vb[c] * dt[c],
                0.5 * dt[c] * (fine[c, g - 1, 3] + fine[c, g, 3]) + 0.5 * (ab[c] * dt[c] * dt[c]),
            )
            bf[c, g] = bf[c, g - 1] + w * step
            if g_end == M and sf[c, g] >= length:
                g_end = min(M, g + reach)
    sel, n_s = _pick_samples(sf, m_f, h, length)
    return fine, tf, sf, bf, sel, n_s


@njit(cache=True)
def _samples(fine: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The level-0 samples' positions, ((n * N), 3) m, row-major over (n, N)."""
    n, N = sel.shape
    q = np.empty((n * N, 3))
    for c in range(n):
        for w in range(N):
            for k in range(3):
                q[c * N + w, k] = fine[c, sel[c, w], k]
    return q


@njit(cache=True)
def _cut(
    fine: np.ndarray,
    tf: np.ndarray,
    sf: np.ndarray,
    sel: np.ndarray,
    n_s: np.ndarray,
    obs: np.ndarray,
    observe: np.ndarray,
    length: float,
    observed_only: bool,
    fence: np.ndarray,
    use_fence: bool,
    mode: int,
    views: tuple,
    frustum: tuple,
    margin: float,
    near_m: float,
    clearing: np.ndarray,
) -> np.ndarray:
    """Cut each path at its first sample unobserved or out of the fence (in place on n_s).

    A sample is observed if it is the first, past ``length``, on a path exempt from the
    test (``observe`` False), or seen free: by ``obs`` (n, N) when ``mode`` is -1, else
    by :func:`~tubefly.planning.map.seen_point` of the map's records in that mode, asked
    only up to the first sample that fails. ``fence`` (2, 3) is the box (inset by the buffer) a
    sample must not be further out of than the path's start. Returns ``unknown`` (n, 2):
    the travelled distance and time of the last sample before the cut (inf: no cut).
    """
    n = sel.shape[0]
    unknown = np.full((n, 2), np.inf)
    if not (observed_only or use_fence):
        return unknown
    known = np.zeros((2, 3))  # the path's start disc, and the take-off clearing
    copy_into(known[1], clearing)
    for c in range(n):
        i0 = sel[c, 0]
        known[0, 0], known[0, 1], known[0, 2] = fine[c, i0, 0], fine[c, i0, 1], margin
        for w in range(n_s[c]):
            i = sel[c, w]
            ok = True
            if observed_only and not (w == 0 or sf[c, i] >= length or not observe[c]):
                if mode >= 0:
                    x, y, z = fine[c, i, 0], fine[c, i, 1], fine[c, i, 2]
                    ok = seen_point(x, y, z, mode, views, frustum, margin, near_m, known)
                else:
                    ok = obs[c, w]
            if ok and use_fence:
                for k in range(3):
                    o = max(max(fence[0, k] - fine[c, i, k], fine[c, i, k] - fence[1, k]), 0.0)
                    o0 = max(max(fence[0, k] - fine[c, i0, k], fine[c, i0, k] - fence[1, k]), 0.0)
                    if not o <= o0 + 1e-9:
                        ok = False
            if not ok:
                last = sel[c, w - 1]
                n_s[c] = w
                unknown[c, 0], unknown[c, 1] = sf[c, last], tf[c, last]
                break
    return unknown


@njit(cache=True)
def _trace_start(
    bf: np.ndarray, sel: np.ndarray, b: float, finest: float, window: int, m_total: int
) -> tuple:
    """The state of the query rounds: ``(ub, ff, fail, pieces, spare, qc, qi, win)``."""
    n, N = sel.shape
    gmax = 0.0
    for c in range(n):
        for w in range(N - 1):
            gmax = max(gmax, bf[c, sel[c, w + 1]] - bf[c, sel[c, w]])
    ub = b + max(gmax, finest)
    ff = np.full((n, m_total), np.nan)
    fail = np.full((n, 4), np.inf)  # first collision (m, s), first point inside (m, s)
    cap = 4 * n * N + 16
    pieces = np.zeros((cap, 3), dtype=np.int64)
    spare = np.zeros((cap, 3), dtype=np.int64)
    qc = np.zeros(n * N + cap, dtype=np.int64)
    qi = np.zeros_like(qc)
    win = np.array([0, window, 0, 0], dtype=np.int64)
    return ub, ff, fail, pieces, spare, qc, qi, win


@njit(cache=True)
def _finish(
    fine: np.ndarray,
    tf: np.ndarray,
    sf: np.ndarray,
    sel: np.ndarray,
    n_s: np.ndarray,
    fail: np.ndarray,
    unknown: np.ndarray,
    length: float,
    backup_margin: float,
    a_stop: float,
    j_stop: float,
    min_commit: float,
) -> tuple:
    """The outcome of :func:`check_primitives` from its rounds' ``fail`` and cut.

    Returns ``(free, collision_m, clear_m, t_end_rel, backup_t_rel, obstacle_t_rel)``.
    """
    n = fail.shape[0]
    obstacle_t = np.empty(n)
    free = np.empty(n, dtype=np.bool_)
    t_end = np.empty(n)
    clear = np.empty(n)
    for c in range(n):
        # the piece ending at a point inside the buffer always fails at the finest level;
        # should rounding leave one without, the point itself bounds the collision
        if fail[c, 2] < fail[c, 0]:
            fail[c, 0], fail[c, 1] = fail[c, 2], fail[c, 3]
        obstacle_t[c] = fail[c, 1] if math.isfinite(fail[c, 0]) else np.inf
        if unknown[c, 0] < fail[c, 0]:
            fail[c, 0], fail[c, 1] = unknown[c, 0], unknown[c, 1]
        free[c] = not math.isfinite(fail[c, 0])
        t_end[c] = tf[c, sel[c, n_s[c] - 1]] if free[c] else fail[c, 1]
        clear[c] = length if free[c] else min(fail[c, 0], length)
    backup = _backup_times(
        fine, tf, sf, clear, t_end, backup_margin, a_stop, j_stop, min_commit, _BACKUP_EVALS
    )
    return free, fail[:, 0].copy(), clear, t_end, backup, obstacle_t


@njit(cache=True)
def _backup_times(
    fine: np.ndarray,
    tf: np.ndarray,
    sf: np.ndarray,
    clear: np.ndarray,
    t_end: np.ndarray,
    backup_margin: float,
    a_stop: float,
    j_stop: float,
    min_commit: float,
    n_eval: int,
) -> np.ndarray:
    """Latest grid time from which a stop along the path fits the certified length, s.

    At every few points of the fine grid (about ``n_eval`` per primitive): travelled
    ``s`` (chords, m) plus the jerk-limited stopping distance from the path speed and
    tangential acceleration (a central difference of the speed on the grid) plus
    ``backup_margin`` (m) must not exceed the certified length, and the point must lie
    before the certified end. The latest such point before the first that fails is the
    branch, if it lies at least ``min_commit`` (s) after the start. The grid is fine
    because a primitive accelerating from rest needs little room to stop in its first
    tenths of a second and much more soon after (at 6 m/s^2 and a 10 m/s^3 stop jerk
    the acceleration alone carries it 1.8 m/s further). Returns (n,) relative times,
    NaN where no branch fits.
    """
    n, M = fine.shape[0], fine.shape[1]
    stride = max(1, -(-M // n_eval))
    out = np.full(n, np.nan)
    for c in range(n):
        found = False
        for i in range(0, M, stride):
            # central difference of the speed (one-sided at the ends)
            if i == 0:
                du = (fine[c, 1, 3] - fine[c, 0, 3]) / max(tf[c, 1] - tf[c, 0], 1e-9)
            elif M <= 2:
                du = 0.0
            else:
                k = min(i, M - 2)
                dt0 = max(tf[c, k] - tf[c, k - 1], 1e-9)
                dt1 = max(tf[c, k + 1] - tf[c, k], 1e-9)
                du = (fine[c, k + 1, 3] - fine[c, k - 1, 3]) / (dt1 + dt0)
            d_stop = max(stop_distance_nb(fine[c, i, 3], du, j_stop, a_stop), 0.0)
            fits = (sf[c, i] + d_stop + backup_margin <= clear[c] + 1e-9) and (
                tf[c, i] <= t_end[c] + 1e-9
            )
            if not fits:
                break
            out[c] = tf[c, i]
            found = True
        # a branch sooner than min_commit after the start commits to nothing but a twitch
        if found and out[c] - tf[c, 0] < min_commit - 1e-9:
            out[c] = np.nan
    return out


@njit(cache=True)
def _take_rows(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``x[rows]`` for a batch of profiles ``(n, 3, S)``."""
    out = np.empty((rows.shape[0], x.shape[1], x.shape[2]))
    for r in range(rows.shape[0]):
        for i in range(x.shape[1]):
            for k in range(x.shape[2]):
                out[r, i, k] = x[rows[r], i, k]
    return out


@njit(cache=True)
def _check_grid(
    t_all: np.ndarray,
    p_all: np.ndarray,
    v_all: np.ndarray,
    a_all: np.ndarray,
    j_all: np.ndarray,
    rows: np.ndarray,
    tau0: np.ndarray,
    observe: np.ndarray,
    fence: np.ndarray,
    use_fence: bool,
    b: float,
    length: float,
    cfg: np.ndarray,
    observed_only: bool,
    grids: tuple,
    cell: float,
    views: tuple,
    frustum: tuple,
    obs_mode: int,
) -> tuple:
    """:func:`check_primitives` against a map of point grids, in one compiled call.

    ``cfg``: (h, finest, max grid, first window, backup margin, a_stop, j_stop,
    min_commit, observed margin, near_m, take-off clearing x, y, radius); ``grids``:
    the two point grids' arrays (:attr:`~tubefly.planning.pointgrid.PointGrid.arrays`);
    ``views`` and ``frustum`` the observed-space records (``obs_mode`` 1 and 2; 0:
    everything observed). The primitives checked are ``rows`` of the batch ``t_all``...
    (the candidates of one search, so that the batch is gathered here).
    """
    h, finest = cfg[0], cfg[1]
    t, p, v = _take_rows(t_all, rows), _take_rows(p_all, rows), _take_rows(v_all, rows)
    a, j = _take_rows(a_all, rows), _take_rows(j_all, rows)
    fine, tf, sf, bf, sel, n_s = _prepare(t, p, v, a, j, tau0, length, h, finest, int(cfg[2]))
    unknown = _cut(
        fine, tf, sf, sel, n_s, _NO_OBS, observe, length, observed_only, fence, use_fence,
        obs_mode, views, frustum, cfg[8], cfg[9], cfg[10:13],
    )  # fmt: skip
    ub, ff, fail, pieces, spare, qc, qi, win = _trace_start(
        bf, sel, b, finest, int(cfg[3]), fine.shape[1]
    )
    # the grids' arrays bound once, not unpacked (and reference-counted) at each query
    ca, la, ba, ua, pa, na, ma = grids[0]
    cb, lb, bb, ub_, pb, nb, mb = grids[1]
    ub2 = ub * ub
    fq = np.zeros(qc.shape[0])
    # typed counters (a literal 0 would compile _trace_round a second time)
    m, n_pieces, rounds, n_queries = np.int64(0), np.int64(0), 0, 0
    while True:
        n_pieces, m = _trace_round(
            qc, qi, fq, m, ff, sf, bf, tf, sel, n_s, fail, pieces, n_pieces, spare, win,
            b, finest,
        )  # fmt: skip
        if m == 0:
            break
        for r in range(m):
            x, y, z = fine[qc[r], qi[r], 0], fine[qc[r], qi[r], 1], fine[qc[r], qi[r], 2]
            best = nearest_sq(x, y, z, ub2, ca, la, ba, ua, pa, na, ma, cell)
            best = nearest_sq(x, y, z, best, cb, lb, bb, ub_, pb, nb, mb, cell)
            fq[r] = capped_distance(best, ub)
        rounds += 1
        n_queries += m
    out = _finish(fine, tf, sf, sel, n_s, fail, unknown, length, cfg[4], cfg[5], cfg[6], cfg[7])
    return out, rounds, n_queries


_CFG: dict[int, tuple[PlannerConfig, np.ndarray]] = {}
_VECTORS: dict[tuple, tuple[PlannerConfig, np.ndarray]] = {}


def _kernel_config(
    config: PlannerConfig, buffer_m: float, clearing: tuple[float, float, float] | None
) -> np.ndarray:
    """:func:`_config_vector` with the take-off ``clearing`` (x, y, radius), once per value.

    Shared between calls, so never written: the kernels only read it (a cycle checks with
    one or two buffers; a read-only flag would make numba compile them again).
    """
    key = (id(config), buffer_m, clearing)
    hit = _VECTORS.get(key)
    if hit is None or hit[0] is not config:
        vec = _config_vector(config, buffer_m)
        if clearing is not None:
            vec[10:13] = clearing
        if len(_VECTORS) > 64:
            _VECTORS.clear()
        hit = _VECTORS[key] = (config, vec)
    return hit[1]


_BOXES: dict[int, tuple[tuple[np.ndarray, np.ndarray], np.ndarray]] = {}


def _fence_box(fence: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The fence's corners as the kernels take them, (2, 3), once per fence tuple.

    The planner hands the same tuple for the same buffer (its corners never modified).
    """
    hit = _BOXES.get(id(fence))
    if hit is None or hit[0] is not fence:
        if len(_BOXES) > 64:
            _BOXES.clear()
        hit = _BOXES[id(fence)] = (fence, np.array([fence[0], fence[1]], dtype=np.float64))
    return hit[1]


def _config_vector(config: PlannerConfig, buffer_m: float) -> np.ndarray:
    """The check's parameters as the kernel takes them (see :func:`_check_grid`)."""
    hit = _CFG.get(id(config))
    if hit is None or hit[0] is not config:
        vec = np.array(
            [
                config.trace_sample_step_m,
                config.trace_min_step_m,
                config.trace_max_grid,
                config.trace_window_samples,
                config.backup_margin_m,
                config.a_stop_mps2,
                config.j_stop_mps3,
                config.min_commit_s,
                0.0,
                config.observed_near_m,
                0.0,  # the take-off clearing (x, y, radius), from the memory
                0.0,
                0.0,
            ],
            dtype=np.float64,
        )
        if len(_CFG) > 64:
            _CFG.clear()
        hit = _CFG[id(config)] = (config, vec)
    vec = hit[1].copy()
    vec[8] = config.observed_margin_fraction * buffer_m
    return vec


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
    rows: np.ndarray | None = None,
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
    travelled distance (sum of chords) under-estimates it. Everything is compiled, the
    queries too against a map that gives its point grids (``kernel_inputs``: the
    persistent map and its newest cloud, :func:`_check_grid`); with any other memory
    (R-TIP's four clouds, k-d trees) its queries run in Python between compiled rounds.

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
        rows: (n,) int64, the primitives of ``seg`` to check (default: all of them, n
            = its batch size); ``tau0``, ``observe`` and the result follow ``rows``.

    Beyond RTIP.md, the result also holds the certified backup of each primitive
    (``backup_t_rel``): the latest sample from which a jerk-limited stop along the path
    (``a_stop_mps2``, ``j_stop_mps3``) ends, ``backup_margin_m`` short of the certified
    length. Committing to a primitive is committing to that stop (``SAFETY.md``).
    """
    b = float(buffer_m)
    length = float(length_m)
    if rows is None:
        n = seg.t.shape[0]
        rows = _all_rows(n)
    else:
        n = rows.shape[0]
    t = np.ascontiguousarray(seg.t, dtype=np.float64)
    p = np.ascontiguousarray(seg.p, dtype=np.float64)
    v = np.ascontiguousarray(seg.v, dtype=np.float64)
    a = np.ascontiguousarray(seg.a, dtype=np.float64)
    j = np.ascontiguousarray(seg.j, dtype=np.float64)
    tau0 = np.ascontiguousarray(np.asarray(tau0, dtype=np.float64).reshape(n))
    obs_mask = np.ones(n, dtype=np.bool_) if observe is None else np.asarray(observe, dtype=bool)
    use_fence = fence is not None
    box = _NO_FENCE if fence is None else _fence_box(fence)
    cfg = _kernel_config(config, b, getattr(memory, "clearing", None))
    grid = getattr(memory, "kernel_inputs", None)
    if grid is not None:
        grids, cell, views, frustum, mode = grid(config)
        (free, coll, clear, t_end, backup, obst), rounds, n_q = _check_grid(
            t, p, v, a, j, rows, tau0, obs_mask, box, use_fence, b, length, cfg,
            bool(config.observed_only), grids, cell, views, frustum, mode,
        )  # fmt: skip
        return CheckResult(free, coll, clear, t_end, rounds, n_q, backup, obst)
    # any other memory (R-TIP's four clouds): its own observed test and distances,
    # between compiled rounds
    t, p, v, a, j = (x[rows] for x in (t, p, v, a, j))
    fine, tf, sf, bf, sel, n_s = _prepare(
        t, p, v, a, j, tau0, length, cfg[0], cfg[1], config.trace_max_grid
    )
    obs = np.ones(sel.shape, dtype=bool)
    if config.observed_only:
        obs = memory.observed(
            _samples(fine, sel),
            half_fov_rad=0.5 * math.radians(config.hfov_deg),
            range_m=config.sensor_range_m,
            near_m=config.observed_near_m,
            margin_m=cfg[8],
        ).reshape(sel.shape)
    unknown = _cut(
        fine, tf, sf, sel, n_s, obs, obs_mask, length, bool(config.observed_only), box,
        use_fence, -1, _NO_VIEWS, _NO_FRUSTUM, 0.0, 0.0, cfg[10:13],
    )  # fmt: skip
    ub, ff, fail, pieces, spare, qc, qi, win = _trace_start(
        bf, sel, b, cfg[1], config.trace_window_samples, fine.shape[1]
    )
    fq = np.zeros(0)
    m, n_pieces, rounds, n_queries = 0, 0, 0, 0
    while True:
        n_pieces, m = _trace_round(
            qc, qi, fq, m, ff, sf, bf, tf, sel, n_s, fail, pieces, n_pieces, spare, win,
            b, cfg[1],
        )  # fmt: skip
        if m == 0:
            break
        fq = memory.distance(fine[qc[:m], qi[:m], :3], ub)
        rounds += 1
        n_queries += m
    free, coll, clear, t_end, backup, obst = _finish(
        fine, tf, sf, sel, n_s, fail, unknown, length, cfg[4], cfg[5], cfg[6], cfg[7]
    )
    return CheckResult(free, coll, clear, t_end, rounds, n_queries, backup, obst)


_ROWS: dict[int, np.ndarray] = {}


def _all_rows(n: int) -> np.ndarray:
    """``np.arange(n)`` (int64), once per n (never written)."""
    rows = _ROWS.get(n)
    if rows is None:
        if len(_ROWS) > 64:
            _ROWS.clear()
        rows = _ROWS[n] = np.arange(n, dtype=np.int64)
    return rows


_NO_FENCE = np.zeros((2, 3))
"""The kernels' fence argument when there is none (``use_fence`` False)."""
_NO_OBS = np.ones((1, 1), dtype=np.bool_)
"""The kernels' precomputed observed test when the map's records are asked instead."""
_NO_VIEWS = (np.full((1, 1, 1), np.nan), np.zeros((1, 3, 3)), np.zeros((1, 3)), 1.0, 0.0, 0, 0)
_NO_FRUSTUM = (np.zeros((0, 3)), np.zeros(0), np.zeros(0), 0.0, 0.0)
"""The kernels' observed-space records when the memory tests its own (mode -1)."""
