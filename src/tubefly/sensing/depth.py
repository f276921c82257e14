"""Forward-facing depth camera: exact ray casting against the poles and the ground.

Lopez, Slotine, How, ICRA 2018, Sec. VII-A: "3-D depth perception was simulated using
the Asus model with a 60deg FOV, 6m maximum range, and 60Hz frame rate". Those three
values are the defaults of :class:`DepthCameraConfig`; everything else is assumed and
says so.

Frames
------
- Optical frame C (REP 103/118 convention): x right, y down, z forward along the
  optical axis. Pixel (row i, column j) looks along ``(u_j, v_i, 1)`` with
  ``u_j = (j + 0.5 - W/2) / f`` and ``v_i = (i + 0.5 - H/2) / f``, square pixels, focal
  length ``f = (W/2) / tan(hfov/2)`` px; so ``vfov = 2 atan(tan(hfov/2) H / W)``.
- Mount frame M: x forward, y left, z up, like the body. ``v_M = A v_C`` with
  ``A = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]`` (optical z -> +x, x -> -y, y -> -z: image
  rows run along -z, columns along -y).
- Body frame B: ``v_B = R(mount_quat) v_M + offset_body_m``; the defaults (identity,
  zero offset) put the camera at the body origin looking along body +x.
- World frame W: ``v_W = R(q) v_B + p`` for the vehicle pose (p, q).

Measurement model
-----------------
The depth image holds the **z-depth** (distance along the optical axis, what real depth
cameras report), in m, NaN where there is no return. A ray returns the first surface it
meets: a pole (a finite solid vertical cylinder: side and top disc) or the ground plane
z = 0. No return when the surface's z-depth exceeds ``max_range_m``, is below
``min_range_m``, or at random with probability ``dropout_prob``. Noise is Gaussian along
the ray with standard deviation ``sigma_z = noise_k_per_m * z^2`` (the quadratic growth of
structured-light / stereo depth error; Khoshelham & Elberink, "Accuracy and resolution of
Kinect depth data", Sensors 2012, report about 4 cm at 5 m for the PrimeSense sensor
of the Asus Xtion, i.e. k ~ 1.5e-3 1/m).

The rays are cast from the **true** pose; the point cloud is back-projected from the
noisy depth with the **estimated** pose, so estimation error shows up in perception
exactly as it does on a real vehicle: shifting the estimated position by e moves every
point by e.

Speed: per frame, the poles that can be seen are gathered once from the world's pole grid
(horizontal distance below the longest ray plus the pole radius, and inside the four
side planes of the view frustum), sorted by distance, and binned by the image columns
(and rows) their bounding boxes project to; each ray tries only its column's poles,
nearest first, and stops at the first that cannot beat its nearest hit. One noisy
64 x 48 frame of world 1, point cloud included, takes about 0.09 ms on one core, of
which the 6144 random draws of its noise take 0.04 ms (``tubefly bench``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydantic import Field, field_validator, model_validator

from tubefly.config import StrictModel
from tubefly.rotation import quat_to_rotmat
from tubefly.world.forest import World, WorldGeometry

HIT_GROUND = -1
"""Hit code of a ray that returned from the ground plane."""
HIT_NONE = -2
"""Hit code of a ray without a return (nothing within range, or closer than min range)."""

# Optical (x right, y down, z forward) -> mount (x forward, y left, z up).
OPTICAL_TO_MOUNT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class DepthCameraConfig(StrictModel):
    """Depth camera parameters (a ``[depth_camera]`` table).

    The frame rate is the scenario's ``rates.camera_hz`` (paper: 60 Hz; default 62.5 Hz,
    the nearest rate that divides the 1 kHz physics).

    Attributes:
        hfov_deg: horizontal field of view, deg (paper: 60).
        width_px: image columns (assumed 64: the Asus 640 x 480 image binned by 10).
        height_px: image rows (assumed 48); the vertical FOV follows from the aspect.
        max_range_m: maximum z-depth of a return, m (paper: 6).
        min_range_m: minimum z-depth of a return, m (assumed 0.2; not in paper).
        noise_k_per_m: k of the depth noise std ``k z^2``, 1/m (assumed 1.5e-3, after
            Khoshelham & Elberink 2012).
        dropout_prob: probability that a pixel returns nothing (assumed 0.02).
        offset_body_m: optical centre in the body frame, m (default: body origin).
        mount_quat: ``[w, x, y, z]`` rotating the camera's mount frame (x forward along
            the optical axis, y left, z up) into the body frame (default: identity).
    """

    hfov_deg: float = Field(60.0, gt=0.0, lt=180.0, allow_inf_nan=False)
    width_px: int = Field(64, ge=1, le=4096)
    height_px: int = Field(48, ge=1, le=4096)
    max_range_m: float = Field(6.0, gt=0.0, allow_inf_nan=False)
    min_range_m: float = Field(0.2, ge=0.0, allow_inf_nan=False)
    noise_k_per_m: float = Field(1.5e-3, ge=0.0, allow_inf_nan=False)
    dropout_prob: float = Field(0.02, ge=0.0, lt=1.0)
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @field_validator("mount_quat")
    @classmethod
    def _unit_quat(cls, q: tuple[float, float, float, float]) -> tuple[float, ...]:
        n = math.sqrt(sum(c * c for c in q))
        if not abs(n - 1.0) < 1e-6:
            raise ValueError(f"must be a unit quaternion [w, x, y, z] (norm {n:g})")
        return q

    @model_validator(mode="after")
    def _ranges(self) -> DepthCameraConfig:
        if not self.min_range_m < self.max_range_m:
            raise ValueError(
                f"min_range_m ({self.min_range_m:g}) must be < max_range_m ({self.max_range_m:g})"
            )
        return self


@dataclass(frozen=True)
class DepthFrame:
    """One depth image and its point cloud.

    Attributes:
        stamp: capture time, s (simulation time).
        depth: (H, W) z-depth along the optical axis, m; NaN where no return.
        points_world: (n, 3) the returns back-projected with the **estimated** pose, m,
            world frame, in row-major pixel order (n = number of finite depths).
        origin_world: (3,) optical centre by the estimated pose, m, world frame.
        R_world_optical: (3, 3) optical -> world rotation by the estimated pose (the one
            the cloud was back-projected with), or None.
    """

    stamp: float
    depth: np.ndarray
    points_world: np.ndarray
    origin_world: np.ndarray
    R_world_optical: np.ndarray | None = None


# ----------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _ray_pole(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, pole: np.ndarray
) -> float:
    """Distance along the unit ray o + t d to the solid finite cylinder ``pole``, or inf.

    Side: |(o + t d - c)_xy|^2 = r^2 with 0 <= z(t) <= h, the near root; the
    camera is outside the cylinder. Top disc: z(t) = h with |(o + t d - c)_xy| <= r,
    only from above.
    """
    fx = ox - pole[0]
    fy = oy - pole[1]
    r = pole[2]
    h = pole[3]
    best = math.inf
    a = dx * dx + dy * dy
    c = fx * fx + fy * fy - r * r
    if a > 1e-18 and c > 0.0:
        hb = fx * dx + fy * dy  # half of the linear coefficient
        disc = hb * hb - a * c
        if hb < 0.0 and disc >= 0.0:
            # Near root (-hb - sqrt(disc)) / a, written without cancellation.
            t = c / (-hb + math.sqrt(disc))
            z = oz + t * dz
            if 0.0 <= z <= h:
                best = t
    if oz > h and dz < 0.0:
        t = (h - oz) / dz
        if t < best:
            qx = fx + t * dx
            qy = fy + t * dy
            if qx * qx + qy * qy <= r * r:
                best = t
    return best


@njit(cache=True)
def _visible_candidates(
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    origin: np.ndarray,
    planes_w: np.ndarray,
    max_ray_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Poles that may be seen: (indices, horizontal surface distances m), nearest first.

    Kept: horizontal distance to the surface below ``max_ray_m``, the camera not inside
    the pole, and the pole not entirely outside any of the frustum side planes
    ``planes_w`` (4, 3) (unit inward normals through the optical centre, world frame).
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    x0, y0, cell, max_r = grid_f[0], grid_f[1], grid_f[2], grid_f[3]
    nx, ny = grid_i[0], grid_i[1]
    reach = max_ray_m + max_r
    ix0 = max(math.floor((ox - reach - x0) / cell), 0)
    ix1 = min(math.floor((ox + reach - x0) / cell), nx - 1)
    iy0 = max(math.floor((oy - reach - y0) / cell), 0)
    iy1 = min(math.floor((oy + reach - y0) / cell), ny - 1)
    idx = np.empty(poles.shape[0], dtype=np.int64)
    key = np.empty(poles.shape[0])
    m = 0
    for ix in range(ix0, ix1 + 1):
        for iy in range(iy0, iy1 + 1):
            c = ix * ny + iy
            for k in range(cell_start[c], cell_start[c + 1]):
                j = cell_items[k]
                ex = poles[j, 0] - ox
                ey = poles[j, 1] - oy
                r = poles[j, 2]
                h = poles[j, 3]
                gap = math.sqrt(ex * ex + ey * ey) - r
                if gap > max_ray_m or (gap < 0.0 and oz <= h):
                    continue
                outside = False
                for s in range(4):
                    d0 = planes_w[s, 0] * ex + planes_w[s, 1] * ey - planes_w[s, 2] * oz
                    d1 = d0 + planes_w[s, 2] * h
                    if d0 < -r and d1 < -r:
                        outside = True
                        break
                if outside:
                    continue
                idx[m] = j
                key[m] = gap
                m += 1
    # nearest first: an insertion sort (a few dozen poles; a small kernel to compile)
    for i in range(1, m):
        k, j_i = key[i], idx[i]
        j = i
        while j > 0 and key[j - 1] > k:
            key[j], idx[j] = key[j - 1], idx[j - 1]
            j -= 1
        key[j], idx[j] = k, j_i
    return idx[:m].copy(), key[:m].copy()


@njit(cache=True)
def _image_bins(
    poles: np.ndarray,
    cand: np.ndarray,
    R_wc: np.ndarray,
    origin: np.ndarray,
    focal_px: float,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which image columns and rows each candidate pole can appear in.

    The pole's bounding box (``x +- r``, ``y +- r``, z from 0 to h) projected into the
    image: its eight corners' pixel coordinates bound the pole's silhouette when all
    lie in front of the camera (a convex set projects inside the hull of its box's
    corners), widened by a pixel for rounding; the whole image otherwise. Returns
    ``(col_start (W + 1,), col_items, rows (n_cand, 2))``: the candidates (as positions
    in ``cand``, in its order) of each column, CSR, and each one's row range.
    """
    n = cand.shape[0]
    spans = np.empty((n, 4), dtype=np.int64)  # column lo, hi, row lo, hi
    for q in range(n):
        pole = poles[cand[q]]
        umin = vmin = np.inf
        umax = vmax = -np.inf
        behind = False
        for corner in range(8):
            x = pole[0] + (pole[2] if corner & 1 else -pole[2]) - origin[0]
            y = pole[1] + (pole[2] if corner & 2 else -pole[2]) - origin[1]
            z = (pole[3] if corner & 4 else 0.0) - origin[2]
            cx = R_wc[0, 0] * x + R_wc[1, 0] * y + R_wc[2, 0] * z
            cy = R_wc[0, 1] * x + R_wc[1, 1] * y + R_wc[2, 1] * z
            cz = R_wc[0, 2] * x + R_wc[1, 2] * y + R_wc[2, 2] * z
            if cz <= 1e-6:
                behind = True
                break
            u = focal_px * cx / cz + 0.5 * width
            v = focal_px * cy / cz + 0.5 * height
            umin, umax = min(umin, u), max(umax, u)
            vmin, vmax = min(vmin, v), max(vmax, v)
        if behind:
            spans[q, 0], spans[q, 1], spans[q, 2], spans[q, 3] = 0, width - 1, 0, height - 1
            continue
        # pixel (i, j) looks through (j + 0.5, i + 0.5): one pixel of slack each side
        spans[q, 0] = max(math.floor(umin - 0.5) - 1, 0)
        spans[q, 1] = min(math.floor(umax - 0.5) + 1, width - 1)
        spans[q, 2] = max(math.floor(vmin - 0.5) - 1, 0)
        spans[q, 3] = min(math.floor(vmax - 0.5) + 1, height - 1)
    col_start = np.zeros(width + 1, dtype=np.int64)
    for q in range(n):
        for jc in range(spans[q, 0], spans[q, 1] + 1):
            col_start[jc + 1] += 1
    for jc in range(width):
        col_start[jc + 1] += col_start[jc]
    fill = col_start[:width].copy()
    col_items = np.empty(col_start[width], dtype=np.int64)
    for q in range(n):  # in candidate order, so each column keeps the nearest-first order
        for jc in range(spans[q, 0], spans[q, 1] + 1):
            col_items[fill[jc]] = q
            fill[jc] += 1
    return col_start, col_items, spans[:, 2:].copy()


@njit(cache=True)
def cast_rays_nb(
    poles: np.ndarray,
    grid_f: np.ndarray,
    grid_i: np.ndarray,
    cell_start: np.ndarray,
    cell_items: np.ndarray,
    rays_c: np.ndarray,
    t_max: np.ndarray,
    planes_c: np.ndarray,
    R_wc: np.ndarray,
    origin: np.ndarray,
    cos_axis: np.ndarray,
    min_range_m: float,
    focal_px: float,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact noise-free cast of every pixel ray from the optical centre ``origin``.

    Args:
        poles: (n, 4) poles ``[x, y, r, h]``, m (:attr:`WorldGeometry.poles`).
        grid_f: pole grid floats (:attr:`WorldGeometry.grid_f`).
        grid_i: pole grid sizes (:attr:`WorldGeometry.grid_i`).
        cell_start: pole grid cell offsets (:attr:`WorldGeometry.cell_start`).
        cell_items: pole grid items (:attr:`WorldGeometry.cell_items`).
        rays_c: (N, 3) unit pixel rays, optical frame, row-major (N = H * W).
        t_max: (N,) longest distance along each ray (z-depth = max range), m.
        planes_c: (4, 3) unit inward normals of the frustum side planes, optical frame.
        R_wc: (3, 3) optical -> world rotation.
        origin: (3,) optical centre, m, world frame.
        cos_axis: (N,) cosine of each ray to the optical axis (z-depth = t cos).
        min_range_m: minimum z-depth of a return, m.
        focal_px: focal length, px.
        width: image columns W.
        height: image rows H.

    Each ray tries only the candidate poles whose projected box covers its pixel
    (:func:`_image_bins`), nearest first, and stops at the first that cannot beat its
    nearest hit: the same hits as trying them all in that order.

    Returns:
        ``(t, hit)``: (N,) distance along each ray to its first surface, m (NaN if none),
        and (N,) the pole index hit, ``HIT_GROUND`` (-1) or ``HIT_NONE`` (-2).
    """
    n_rays = rays_c.shape[0]
    planes_w = np.empty((4, 3))
    for s in range(4):
        for a in range(3):
            planes_w[s, a] = (
                R_wc[a, 0] * planes_c[s, 0]
                + R_wc[a, 1] * planes_c[s, 1]
                + R_wc[a, 2] * planes_c[s, 2]
            )
    max_ray = 0.0
    for p in range(n_rays):
        max_ray = max(max_ray, t_max[p])
    cand, key = _visible_candidates(
        poles, grid_f, grid_i, cell_start, cell_items, origin, planes_w, max_ray
    )
    col_start, col_items, rows = _image_bins(poles, cand, R_wc, origin, focal_px, width, height)
    ox, oy, oz = origin[0], origin[1], origin[2]
    t_out = np.empty(n_rays)
    hit_out = np.empty(n_rays, dtype=np.int64)
    d = np.empty((n_rays, 3))
    # first the rays in the world and their ground returns, in a loop of their own (it
    # compiles to vector code), then the poles of each ray's column
    for p in range(n_rays):
        rx, ry, rz = rays_c[p, 0], rays_c[p, 1], rays_c[p, 2]
        dx = R_wc[0, 0] * rx + R_wc[0, 1] * ry + R_wc[0, 2] * rz
        dy = R_wc[1, 0] * rx + R_wc[1, 1] * ry + R_wc[1, 2] * rz
        dz = R_wc[2, 0] * rx + R_wc[2, 1] * ry + R_wc[2, 2] * rz
        d[p, 0], d[p, 1], d[p, 2] = dx, dy, dz
        down = dz < 0.0 and oz >= 0.0
        tg = -oz / dz if down else np.inf
        ground = down and tg < t_max[p]
        t_out[p] = tg if ground else t_max[p]
        hit_out[p] = -1 if ground else -2
    for row in range(height):
        for col in range(width):
            k0, k1 = col_start[col], col_start[col + 1]
            if k0 == k1:
                continue
            p = row * width + col
            best = t_out[p]
            hit = hit_out[p]
            dx, dy, dz = d[p, 0], d[p, 1], d[p, 2]
            for k in range(k0, k1):
                q = col_items[k]
                if key[q] >= best:
                    break
                if row < rows[q, 0] or row > rows[q, 1]:
                    continue
                j = cand[q]
                t = _ray_pole(ox, oy, oz, dx, dy, dz, poles[j])
                if t < best:
                    best = t
                    hit = j
            t_out[p] = best
            hit_out[p] = hit
    for p in range(n_rays):
        if hit_out[p] == -2 or t_out[p] * cos_axis[p] < min_range_m:
            t_out[p] = math.nan
            hit_out[p] = -2
    return t_out, hit_out


@njit(cache=True)
def measure_nb(
    t: np.ndarray,
    rays_c: np.ndarray,
    cos_axis: np.ndarray,
    std_normal: np.ndarray,
    uniform: np.ndarray,
    noisy: bool,
    noise_k_per_m: float,
    dropout_prob: float,
    min_range_m: float,
    max_range_m: float,
    R_wc_est: np.ndarray,
    origin_est: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy z-depth of each ray and the point cloud back-projected with the estimated pose.

    ``z = t cos + k z^2 n`` (n standard normal), dropped with probability
    ``dropout_prob`` or outside ``[min_range_m, max_range_m]``; each return becomes the
    world point ``origin_est + R_wc_est (z / cos) ray_c``.

    Returns:
        ``(depth (N,), points (n, 3))``: z-depth, m (NaN: no return), and world points, m.
    """
    n_rays = t.shape[0]
    depth = np.empty(n_rays)
    n = 0
    for p in range(n_rays):
        z = t[p] * cos_axis[p]
        if noisy and z == z:
            z += noise_k_per_m * z * z * std_normal[p]
            if uniform[p] < dropout_prob:
                z = math.nan
        if not (min_range_m <= z <= max_range_m):
            z = math.nan
        else:
            n += 1
        depth[p] = z
    points = np.empty((n, 3))
    k = 0
    for p in range(n_rays):
        z = depth[p]
        if z != z:
            continue
        s = z / cos_axis[p]
        vx, vy, vz = s * rays_c[p, 0], s * rays_c[p, 1], s * rays_c[p, 2]
        for a in range(3):
            points[k, a] = (
                origin_est[a] + R_wc_est[a, 0] * vx + R_wc_est[a, 1] * vy + (R_wc_est[a, 2] * vz)
            )
        k += 1
    return depth, points


# ------------------------------------------------------------------------ camera
def _as_geometry(world: World | WorldGeometry) -> WorldGeometry:
    return world.geometry if isinstance(world, World) else world


def _unit_quat(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q / math.sqrt(float(q @ q))


class DepthCamera:
    """A pinhole depth camera rigidly mounted on the vehicle (see the module docs).

    Attributes:
        config: the parameters.
        width, height: image size, px.
        focal_px: focal length f, px.
        vfov_deg: vertical field of view, deg (from the aspect ratio).
        rays_optical: (H * W, 3) unit pixel rays, optical frame, row-major.
        cos_axis: (H * W,) cosine of each ray to the optical axis.
        t_max: (H * W,) distance along each ray at the maximum z-depth, m.
        R_body_optical: (3, 3) optical -> body rotation.
        offset_body: (3,) optical centre, m, body frame.
    """

    def __init__(self, config: DepthCameraConfig | None = None) -> None:
        """Precompute the pixel rays of ``config`` (default: the paper's camera)."""
        self.config = config if config is not None else DepthCameraConfig()
        c = self.config
        self.width, self.height = c.width_px, c.height_px
        tan_h = math.tan(math.radians(c.hfov_deg) / 2.0)
        self.focal_px = (self.width / 2.0) / tan_h
        tan_v = (self.height / 2.0) / self.focal_px
        self.vfov_deg = math.degrees(2.0 * math.atan(tan_v))
        u = (np.arange(self.width) + 0.5 - self.width / 2.0) / self.focal_px
        v = (np.arange(self.height) + 0.5 - self.height / 2.0) / self.focal_px
        uu, vv = np.meshgrid(u, v)  # (H, W): rows i, columns j
        rays = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
        norm = np.linalg.norm(rays, axis=1)
        self.rays_optical = np.ascontiguousarray(rays / norm[:, None])
        self.cos_axis = np.ascontiguousarray(1.0 / norm)
        self.t_max = c.max_range_m * norm
        planes = np.array(
            [[1.0, 0.0, tan_h], [-1.0, 0.0, tan_h], [0.0, 1.0, tan_v], [0.0, -1.0, tan_v]]
        )
        self._planes_c = planes / np.linalg.norm(planes, axis=1)[:, None]
        self.R_body_optical = quat_to_rotmat(np.array(c.mount_quat, dtype=np.float64)) @ (
            OPTICAL_TO_MOUNT
        )
        self.offset_body = np.array(c.offset_body_m, dtype=np.float64)

    @property
    def max_ray_length_m(self) -> float:
        """Longest distance along any pixel ray within the maximum z-depth, m."""
        return float(self.t_max.max())

    def ray_directions_body(self) -> np.ndarray:
        """(H, W, 3) unit pixel rays in the body frame."""
        return (self.rays_optical @ self.R_body_optical.T).reshape(self.height, self.width, 3)

    def optical_pose(self, position: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(R_world_optical (3, 3), optical centre (3,) m world)`` for a vehicle pose.

        ``position`` (3,) m world frame and ``quat`` ``[w, x, y, z]`` body -> world.
        """
        R_wb = quat_to_rotmat(_unit_quat(quat))
        p = np.asarray(position, dtype=np.float64)
        return np.ascontiguousarray(R_wb @ self.R_body_optical), p + R_wb @ self.offset_body

    def _cast_ranges(
        self, world: World | WorldGeometry, position: np.ndarray, quat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact ray ranges (m, along each ray) and hits from a true body pose."""
        g = _as_geometry(world)
        R_wc, origin = self.optical_pose(position, quat)
        t, hit = cast_rays_nb(
            *g.args,
            self.rays_optical,
            self.t_max,
            self._planes_c,
            R_wc,
            origin,
            self.cos_axis,
            self.config.min_range_m,
            self.focal_px,
            self.width,
            self.height,
        )
        return t, hit

    def cast(
        self, world: World | WorldGeometry, position: np.ndarray, quat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free truth from a vehicle pose: z-depth (H, W) m (NaN: none), hit (H, W).

        ``hit`` holds the index of the pole each pixel sees, ``HIT_GROUND`` or
        ``HIT_NONE``. Truth only (tests, metrics): flight software uses :meth:`render`.
        """
        t, hit = self._cast_ranges(world, position, quat)
        shape = (self.height, self.width)
        return (t * self.cos_axis).reshape(shape), hit.reshape(shape)

    def render(
        self,
        world: World | WorldGeometry,
        true_position: np.ndarray,
        true_quat: np.ndarray,
        est_position: np.ndarray,
        est_quat: np.ndarray,
        rng: np.random.Generator | None,
        *,
        stamp: float = 0.0,
    ) -> DepthFrame:
        """One frame: rays cast from the true pose, cloud built with the estimated pose.

        See :meth:`render_with_hits`, of which this is the frame alone.
        """
        frame, _ = self.render_with_hits(
            world, true_position, true_quat, est_position, est_quat, rng, stamp=stamp
        )
        return frame

    def render_with_hits(
        self,
        world: World | WorldGeometry,
        true_position: np.ndarray,
        true_quat: np.ndarray,
        est_position: np.ndarray,
        est_quat: np.ndarray,
        rng: np.random.Generator | None,
        *,
        stamp: float = 0.0,
    ) -> tuple[DepthFrame, np.ndarray]:
        """One frame: rays cast from the true pose, cloud built with the estimated pose.

        Args:
            world: the world (or its :attr:`World.geometry`).
            true_position: (3,) true body position, m, world frame.
            true_quat: (4,) true attitude ``[w, x, y, z]``, body -> world.
            est_position: (3,) estimated body position, m, world frame.
            est_quat: (4,) estimated attitude ``[w, x, y, z]``, body -> world.
            rng: source of the depth noise and dropouts; ``None`` for the deterministic
                noise-free mode (no noise, no dropout; range limits still apply).
            stamp: capture time, s.

        Returns:
            The :class:`DepthFrame`, and the truth of what each pixel's ray met ((H, W):
            a pole index, ``HIT_GROUND`` or ``HIT_NONE``; noise and dropouts aside), for
            metrics only: flight software gets the frame alone.
        """
        c = self.config
        t, hit = self._cast_ranges(world, true_position, true_quat)
        n_rays = t.shape[0]
        if rng is None:
            normal = uniform = np.zeros(n_rays)
        else:
            normal = rng.standard_normal(n_rays)
            uniform = rng.random(n_rays)
        R_est, origin_est = self.optical_pose(est_position, est_quat)
        depth, points = measure_nb(
            t,
            self.rays_optical,
            self.cos_axis,
            normal,
            uniform,
            rng is not None,
            c.noise_k_per_m,
            c.dropout_prob,
            c.min_range_m,
            c.max_range_m,
            R_est,
            origin_est,
        )
        frame = DepthFrame(
            stamp=float(stamp),
            depth=depth.reshape(self.height, self.width),
            points_world=points,
            origin_world=origin_est,
            R_world_optical=R_est,
        )
        return frame, hit.reshape(self.height, self.width)
