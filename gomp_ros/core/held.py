"""The held object: the picked object's outline and height as the planner's collision points take it
(``object_footprint``, ``nominal_points``) and as the check's box fixed to the TCP (``held_object``), from its
sensed top face. Imports no ROS."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from gomp_ros.core.context import PlannerContext
from gomp_ros.core.geometry import invert_transform
from gomp_ros.core.heightmap import HeightMap
from gomp_ros.core.obstacles import CAP_SLIDE, DILATE_FAR, DILATE_NEAR
from gomp_ros.core.robotcheck import HeldObject

JAW_MARGIN = 0.003  # m, the picked object ends at least this far inside the jaws
TALL_HELD = 0.03  # m: a held object taller than this has its box's top corners as collision points too (tilted
# 20 degrees, its top swings 1 cm more than its bottom: the envelope's dilation beside the grasp)
CAP_MARGIN = 0.002  # m, how far below its nominal start height a gripper point in the picked cells may go


_FaceBox = tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float], tuple[float, float], np.ndarray]


def _face_box(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float) -> _FaceBox | None:
    """The picked object's box in the plane, as the planner's outline (``object_footprint``) and the check's
    held object (``held_object``) both take it: the grasp axis a (2,) (horizontal, unit), the top face's cell
    centres' offsets from the TCP of the grasp (4, 4) along it (u) and its normal (w), their extents (lo, hi)
    (u's no farther than ``jaw`` m either way across the jaws), and the face (ny, nx) bool. None for an empty
    face or a grasp axis that is not near horizontal."""
    axis = grasp[:2, 0]
    norm = float(np.hypot(axis[0], axis[1]))
    face = _top_face(raw, region)
    ys, xs = np.nonzero(face)
    if len(ys) == 0 or norm < 0.3:
        return None
    a = axis / norm
    dx = raw.origin[0] + xs * raw.cell - grasp[0, 3]
    dy = raw.origin[1] + ys * raw.cell - grasp[1, 3]
    u, w = dx * a[0] + dy * a[1], -dx * a[1] + dy * a[0]
    return (a, u, w, (max(float(u.min()), -jaw), min(float(u.max()), jaw)), (float(w.min()), float(w.max())),
            face)


def object_footprint(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float, extent: float = 0.0,
                     spacing: float = DILATE_FAR) -> tuple[tuple[float, ...], ...]:
    """The picked object's bottom outline as (x, y) m offsets in the base frame from the TCP of the grasp
    (4, 4), and, when something taller than TALL_HELD is held, the outline's four corners at the box's top too, as
    (x, y, z) with z the top's height over the TCP (a tall object tilting as the gripper turns swings its top
    corners wider than its bottom's), and points along the bottom outline's sides no farther apart than twice
    ``spacing`` (DILATE_FAR: most objects need none; DILATE_NEAR, the pick zone's smaller envelope, for a repair:
    ``planner``): in each of the eight directions of the grasp axis and its normal
    (horizontal) and their diagonals:
    the corner or side's middle of the box that ``held_object`` (and so the check) takes for it (the extent
    of its top face's cells along the axis, no farther than ``jaw`` m across the jaws, and along the normal);
    where that point is over a neighbour at the pick (a cell off the object within DILATE_NEAR higher than
    CAP_SLIDE above its bottom, ``extent`` m under the TCP: the box is larger than an object turned against
    the jaws, and the check passes what starts inside), the face's own farthest cell in that direction.
    Empty for a grasp whose axis is not near horizontal or an empty region."""
    box = _face_box(raw, region, grasp, jaw)
    if box is None:
        return ()
    a, u, w, us, ws, _ = box
    others = np.where(region, -np.inf, raw.z)
    reach = int(np.ceil(DILATE_NEAR / raw.cell))
    bottom = float(grasp[2, 3]) - extent

    def over_neighbour(x: float, y: float) -> bool:
        ix = int(round((grasp[0, 3] + x - raw.origin[0]) / raw.cell))
        iy = int(round((grasp[1, 3] + y - raw.origin[1]) / raw.cell))
        near = others[max(iy - reach, 0): iy + reach + 1, max(ix - reach, 0): ix + reach + 1]
        return near.size > 0 and float(near.max()) > bottom + CAP_SLIDE

    out: list[tuple[float, ...]] = []
    tops: list[tuple[float, ...]] = []
    rise = float(raw.z[box[5]].max()) - float(grasp[2, 3])  # the box's top (its face's highest cell) over the TCP
    for su, sw in ((1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1)):
        uk = us[1] if su > 0 else us[0] if su < 0 else (us[0] + us[1]) / 2
        wk = ws[1] if sw > 0 else ws[0] if sw < 0 else (ws[0] + ws[1]) / 2
        corner = (uk * a[0] - wk * a[1], uk * a[1] + wk * a[0])
        if extent > 0 and over_neighbour(*corner):
            k = int(np.argmax(su * u + sw * w))
            uk, wk = min(max(float(u[k]), -jaw), jaw), float(w[k])
            corner = (uk * a[0] - wk * a[1], uk * a[1] + wk * a[0])
        if corner not in out:
            out.append(corner)
            if su and sw and extent > 0 and rise + extent > TALL_HELD:
                tops.append((*corner, rise))
    if extent <= 0 or len(out) < 2:
        return (*out, *tops)
    # along the outline's sides, as many more as keep every point of them within ``spacing`` of one (the map's
    # envelope, dilated by DILATE_FAR away from the grasp, then holds the whole bottom edge clear, not only its
    # points; in the pick zone, dilated by DILATE_NEAR, the edge between two of them can pass over a neighbour)
    ring = np.array(out + out[:1])
    sides: list[tuple[float, ...]] = []
    for p0, p1 in zip(ring[:-1], ring[1:], strict=True):
        n = int(np.ceil(np.linalg.norm(p1 - p0) / (2 * spacing) - 1e-9))
        sides += [tuple(float(v) for v in p0 + (p1 - p0) * k / n) for k in range(1, n)]
    return (*out, *sides, *tops)


def _top_face(raw: HeightMap, region: np.ndarray) -> np.ndarray:
    """The picked object's top face: its cells (``obstacles.picked_region``, grown by a cell for its edges and
    with its shadow) less a cell all round, and only those the camera saw (a filled shadow between the object
    and a wall looks like more of its top); the region itself when nothing is left."""
    inner = ndimage.binary_erosion(region, iterations=1) & raw.observed
    return inner if inner.any() else region


def held_object(raw: HeightMap, region: np.ndarray, grasp: np.ndarray, jaw: float, extent: float,
                tcp_start: np.ndarray) -> HeldObject | None:
    """The held object as a box fixed to the TCP, from its sensed top face at the grasp (4, 4): across the
    grasp axis (horizontal) and along its normal the extent of the face's cell centres (max-pooled cells at
    its edges hold its top wherever it covers them: the centres are within half a cell of its sides; at most
    ``jaw`` m either way across the jaws), from ``extent`` m below the TCP up to the face's highest cell;
    placed in the TCP frame of the motion's start tcp_start (4, 4). None when nothing is held or sensed, or
    the grasp axis is not near horizontal."""
    box = _face_box(raw, region, grasp, jaw) if extent > 0 else None
    if box is None:
        return None
    a2, _, _, (u_lo, u_hi), (w_lo, w_hi), face = box
    a = np.array([a2[0], a2[1], 0.0])
    b = np.array([-a[1], a[0], 0.0])
    bottom = float(grasp[2, 3]) - extent
    top = max(float(raw.z[face].max()), bottom + raw.cell)
    centre = grasp[:3, 3] + (u_lo + u_hi) / 2 * a + (w_lo + w_hi) / 2 * b
    centre[2] = (bottom + top) / 2
    size = np.array([max(u_hi - u_lo, raw.cell), w_hi - w_lo, top - bottom])
    rot = tcp_start[:3, :3].T
    return HeldObject(rot @ (centre - tcp_start[:3, 3]), rot @ np.column_stack([a, b, [0.0, 0.0, 1.0]]), size)


def nominal_points(ctx: PlannerContext, tcp: np.ndarray, extent: float,
                   footprint: tuple[tuple[float, float], ...] = ()) -> np.ndarray:
    """(P, 3) m, the collision points with the TCP at pose tcp (4, 4), whatever the IK branch."""
    tool0 = tcp @ invert_transform(ctx.model.tcp_offset)
    frames = {"tcp": tcp, "tool0": tool0}
    return np.array([frames[f][:3, :3] @ np.asarray(o) + frames[f][:3, 3]
                     for f, o in ctx.points_holding(tcp, extent, footprint)])
