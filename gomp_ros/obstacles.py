"""Obstacle model of one candidate: a required-height field over the bin and the static boxes.

Each collision point p (TCP, fingertips, finger roots, flange, the held object's bottom) must satisfy
``z(p) >= r(x(p), y(p))`` and lie outside every box by the clearance. r is the height map with the picked
object removed, dilated (a bigger disk away from the grasp than beside it, where the fingers go down between
objects), smoothed and raised by the clearance. The rows are linearized with r's lateral gradient:
``(J_z - r_x J_x - r_y J_y) dq >= r - z`` so that a point near a wall is pushed away from it, not only up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gomp_ros.heightmap import FLOOR_Z, HeightMap

DILATE_FAR = 0.02  # m, envelope radius away from the grasp
DILATE_NEAR = 0.01  # m, envelope radius in the pick zone (fingers go between objects)
SMOOTH = 0.005  # m, box-filter half width of the envelope
TOP_TOLERANCE = 0.012  # m, height band of the picked object's top face
OBJECT_RADIUS = 0.15  # m, the picked object's region is searched within this radius
MAX_SLOPE = 3.0  # largest lateral gradient used in a linearized row


@dataclass(frozen=True)
class ObstacleModel:
    """Required heights and boxes for one candidate.

    req: required height of any collision point (m, base_link), clearance included.
    cleared: cells of the picked object; there point j needs only min(req, caps[j]).
    caps: (P,) m per collision point, its height at the nominal grasp (a little less).
    base: the raw map without the picked object. In the pick ``zone`` a point also needs only
    min(req, caps[j]) over cells that are below caps[j] in ``base``: the gripper may be wherever it is at
    the grasp (the grasp planner put it there) and leave it upwards, but not move sideways into anything
    sensed above its own start height.
    boxes: (K, 6) centre xyz, size xyz (m).
    """

    req: HeightMap
    cleared: np.ndarray  # (ny, nx) bool
    caps: np.ndarray  # (P,)
    boxes: np.ndarray
    clearance: float
    base: HeightMap | None = None
    zone: np.ndarray | None = None  # (ny, nx) bool

    def required(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Required height and its gradient at points pos (..., P, 3).

        Returns r (..., P) m and g (..., P, 2). Off the map: the table plus clearance, flat.
        """
        m = self.req
        f = (pos[..., :2] - m.origin) / m.cell
        ny, nx = m.shape
        fx = np.clip(f[..., 0], 0.0, nx - 1.000001)
        fy = np.clip(f[..., 1], 0.0, ny - 1.000001)
        ix = np.floor(fx).astype(int)
        iy = np.floor(fy).astype(int)
        tx, ty = fx - ix, fy - iy
        z = m.z
        z00, z01 = z[iy, ix], z[iy, ix + 1]
        z10, z11 = z[iy + 1, ix], z[iy + 1, ix + 1]
        r = (1 - ty) * ((1 - tx) * z00 + tx * z01) + ty * ((1 - tx) * z10 + tx * z11)
        gx = ((1 - ty) * (z01 - z00) + ty * (z11 - z10)) / m.cell
        gy = ((1 - tx) * (z10 - z00) + tx * (z11 - z01)) / m.cell
        inside = (f[..., 0] >= 0) & (f[..., 0] <= nx - 1) & (f[..., 1] >= 0) & (f[..., 1] <= ny - 1)
        jy, jx = np.rint(fy).astype(int), np.rint(fx).astype(int)
        caps = self.caps[: pos.shape[-2]]  # points are the gripper's, then (optionally) the object's
        free = self.cleared[jy, jx]
        if self.zone is not None and self.base is not None:
            free = free | (self.zone[jy, jx] & (self.base.z[jy, jx] <= caps))
        capped = free & inside & (caps < r)
        r = np.where(capped, caps, r)
        g = np.stack([gx, gy], axis=-1)
        # a wall's slope is a poor linear model over a step: cap it so steps stay sane
        norm = np.linalg.norm(g, axis=-1, keepdims=True)
        g = g * np.minimum(1.0, MAX_SLOPE / np.maximum(norm, 1e-12))
        g = np.where((capped | ~inside)[..., None], 0.0, g)
        r = np.where(inside, r, FLOOR_Z + self.clearance)
        return r, g

    def height_rows(self, pos: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearized height constraints ``coef . dq >= lower``.

        pos: (M, P, 3) m, jac: (M, P, 3, n) m/rad. Returns coef (M, P, n), lower (M, P) m.
        """
        r, g = self.required(pos)
        coef = jac[..., 2, :] - g[..., 0:1] * jac[..., 0, :] - g[..., 1:2] * jac[..., 1, :]
        return coef, r - pos[..., 2]

    def box_distance(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m) to the nearest box and its gradient, at points pos (..., 3).

        Returns sd (...) and n (..., 3); +inf and 0 when there are no boxes.
        """
        if len(self.boxes) == 0:
            return np.full(pos.shape[:-1], np.inf), np.zeros(pos.shape)
        c = self.boxes[:, :3]
        e = self.boxes[:, 3:] / 2
        rel = pos[..., None, :] - c  # (..., K, 3)
        d = np.abs(rel) - e
        out = np.maximum(d, 0.0)
        norm_out = np.linalg.norm(out, axis=-1)
        inside_sd = d.max(axis=-1)
        sd = np.where(norm_out > 0, norm_out, inside_sd)
        k = np.argmin(sd, axis=-1)
        take = np.take_along_axis
        sd_k = take(sd, k[..., None], axis=-1)[..., 0]
        out_k = take(out, k[..., None, None], axis=-2)[..., 0, :]
        d_k = take(d, k[..., None, None], axis=-2)[..., 0, :]
        rel_k = take(rel, k[..., None, None], axis=-2)[..., 0, :]
        sign = np.where(rel_k >= 0, 1.0, -1.0)
        n_out = sign * out_k / np.maximum(np.linalg.norm(out_k, axis=-1, keepdims=True), 1e-12)
        axis = np.argmax(d_k, axis=-1)
        n_in = np.zeros_like(rel_k)
        np.put_along_axis(n_in, axis[..., None], take(sign, axis[..., None], axis=-1), axis=-1)
        n = np.where((sd_k > 0)[..., None], n_out, n_in)
        return sd_k, n

    def box_rows(self, pos: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearized box constraints ``coef . dq >= lower`` (M, P, n), (M, P) for the nearest box."""
        sd, n = self.box_distance(pos)
        coef = np.einsum("mpk,mpkj->mpj", n, jac)
        return coef, self.clearance - sd


def picked_region(raw: HeightMap, grasp: np.ndarray, jaw_half_width: float) -> np.ndarray:
    """Cells of the object under the grasp (4, 4): its connected top face, grown by one cell for the edges.

    The top is the highest cell within 1.5 cm of the TCP (which is a little below it). The object lies
    between the jaws, so the face is searched only in the slab |(p - tcp) . x| < jaw_half_width across the
    grasp axis (x) and within OBJECT_RADIUS along it: a neighbour at the same height that touches the face
    in the height map (occlusion fill, a tilted camera) is not erased with it.
    """
    xy = grasp[:2, 3]
    iy, ix, inside = raw.index(xy[None])
    mask = np.zeros(raw.shape, dtype=bool)
    if not inside[0]:
        return mask
    top = float(raw.max_in_disk(xy[None], 0.015)[0])
    if top < grasp[2, 3] - 0.05:
        return mask  # nothing sensed at the grasp: nothing to remove
    X, Y = raw.cell_xy()
    dx, dy = X - xy[0], Y - xy[1]
    near = dx**2 + dy**2 <= OBJECT_RADIUS**2
    axis = grasp[:2, 0]
    if np.linalg.norm(axis) > 0.3:
        axis = axis / np.linalg.norm(axis)
        near &= np.abs(dx * axis[0] + dy * axis[1]) <= jaw_half_width
    band = near & (np.abs(raw.z - top) <= TOP_TOLERANCE)
    labels, _ = ndimage.label(band)
    r = 3
    window = labels[max(iy[0] - r, 0): iy[0] + r + 1, max(ix[0] - r, 0): ix[0] + r + 1]
    ids = window[window > 0]
    if len(ids) == 0:
        return mask
    mask = labels == np.bincount(ids).argmax()
    mask = ndimage.binary_dilation(mask, iterations=1) & near
    # the shadow the object casts for a tilted camera was filled from the object itself: it goes too
    hidden = near & ~raw.observed
    grown = ndimage.binary_dilation(mask, iterations=1)
    labels, _ = ndimage.label(hidden | mask)
    ids = np.unique(labels[grown & (hidden | mask)])
    return mask | (np.isin(labels, ids[ids > 0]) & hidden)


def without_picked(raw: HeightMap, grasp: np.ndarray, jaw_half_width: float) -> tuple[HeightMap, np.ndarray]:
    """The raw map with the object under the grasp (4, 4) lowered to the floor around it, and its cells."""
    region = picked_region(raw, grasp, jaw_half_width)
    z = raw.z.copy()
    if region.any():
        ring = ndimage.binary_dilation(region, iterations=3) & ~region
        floor = float(np.min(z[ring])) if ring.any() else FLOOR_Z
        z[region] = min(floor, float(grasp[2, 3]))
    return HeightMap(raw.origin, raw.cell, z, raw.observed), region


def build_obstacles(base: HeightMap, region: np.ndarray, grasp: np.ndarray, caps: np.ndarray,
                    boxes: np.ndarray, clearance: float, pick_radius: float) -> ObstacleModel:
    """The obstacle model for a candidate whose TCP pose at the pick is ``grasp`` (4, 4).

    base, region: the map without the picked object and its cells (``without_picked``).
    caps: (P,) lowest heights the collision points have at the nominal grasp (for the cleared cells).
    pick_radius: m, radius of the zone around the grasp where the smaller envelope applies.
    """
    xy = grasp[:2, 3]
    far = base.dilated(DILATE_FAR).z
    near = base.dilated(DILATE_NEAR).z
    X, Y = base.cell_xy()
    zone = (X - xy[0]) ** 2 + (Y - xy[1]) ** 2 <= pick_radius**2
    env = HeightMap(base.origin, base.cell, np.where(zone, near, far), base.observed).smoothed(SMOOTH)
    req = HeightMap(base.origin, base.cell, env.z + clearance, base.observed)
    return ObstacleModel(req=req, cleared=region, caps=np.asarray(caps, float),
                         boxes=np.asarray(boxes, float).reshape(-1, 6), clearance=clearance, base=base, zone=zone)
