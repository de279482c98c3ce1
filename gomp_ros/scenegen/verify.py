"""Check a planned trajectory against a generated scene's ground truth (for tests and the benchmark).

Independent of the planner's own model: the true solids instead of the depth image, the picked object's
real size, the robot's own collision meshes, and the tolerances of an acceptance check: limits as the
controller interpolates within 2% (velocity) and 10% (acceleration), the fingers' points clear of the true
geometry within 5 mm, every arm link's mesh clear of every true solid and the table (coal, exact), the
gripper's boxes and the true held object within CONTACT_TOL, start and end within 2 mm and 2 degrees of
their pose sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gomp_ros.core.geometry import pose_to_matrix, rot_x, rot_z
from gomp_ros.core.robot import RobotModel

from .model import SceneTruth

VEL_TOL = 1.02
ACC_TOL = 1.10
CLEAR_TOL = 0.005  # m
POS_TOL = 0.002  # m
ANGLE_TOL = np.deg2rad(2.0)
SAMPLES = 8  # per segment


@dataclass(frozen=True)
class TruthReport:
    ok: bool
    failures: tuple[str, ...] = ()
    velocity_ratio: float = 0.0
    acceleration_ratio: float = 0.0
    min_clearance: float = np.inf
    start_error: tuple[float, float] = (0.0, 0.0)
    goal_error: tuple[float, float] = (0.0, 0.0)
    extra: dict[str, float] = field(default_factory=dict)


def _hermite(q: np.ndarray, v: np.ndarray, dt: float, s: np.ndarray) -> tuple[np.ndarray, ...]:
    q0, q1, v0, v1 = q[:-1, None], q[1:, None], v[:-1, None] * dt, v[1:, None] * dt
    s = s[None, :, None]
    pos = (2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * v0 + (-2 * s**3 + 3 * s**2) * q1 \
        + (s**3 - s**2) * v1
    vel = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * q1
           + (3 * s**2 - 2 * s) * v1) / dt
    acc = ((12 * s - 6) * q0 + (6 * s - 4) * v0 + (-12 * s + 6) * q1 + (6 * s - 2) * v1) / dt**2
    return pos, vel, acc


def _set_error(tcp: np.ndarray, target: np.ndarray, axis: int, limit: float) -> tuple[float, float]:
    """Distance of a TCP pose to {target rotated about its own axis by |a| <= limit}: (m, rad)."""
    rot = (rot_x, None, rot_z)[axis]
    angles = np.linspace(-limit, limit, max(3, int(np.ceil(2 * limit / 0.002)) + 1)) if limit > 0 else [0.0]
    best = np.inf
    for a in angles:
        rel = (target[:3, :3] @ rot(a)).T @ tcp[:3, :3]
        best = min(best, float(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))))
    return float(np.linalg.norm(tcp[:3, 3] - target[:3, 3])), best


def verify(truth: SceneTruth, candidate: int, q: np.ndarray, v: np.ndarray, t_step: float, model: RobotModel,
           v_max: np.ndarray, a_max: np.ndarray, grasp_limit: float, place_limit: float,
           gripper_half_width: float = 0.045, finger_length: float = 0.05,
           gripper_boxes: np.ndarray | None = None) -> TruthReport:
    """Check waypoints q, v (H+1, n) of the trajectory planned for ``candidate`` against the truth: limits,
    the fingers' points and the held object's bottom over the true heights, the end poses, and the whole
    robot (``verify_robot``: every link's collision mesh, the gripper's boxes, default the planner's
    ``robot.gripper_boxes`` default, and the true held object against the true solids)."""
    failures: list[str] = []
    pos, vel, acc = _hermite(q, v, t_step, np.arange(SAMPLES + 1) / SAMPLES)
    vr = float(np.max(np.abs(vel) / v_max))
    ar = float(np.max(np.abs(acc) / a_max))
    if vr > VEL_TOL:
        failures.append(f"velocity {vr:.3f}x the limit")
    if ar > ACC_TOL:
        failures.append(f"acceleration {ar:.3f}x the limit")
    if np.any(v[-1] != 0.0):
        failures.append("final velocity not zero")
    qs = pos.reshape(-1, q.shape[1])
    cand = truth.candidates[candidate]
    tcp0 = model.fk(q[0])
    down = tcp0[:3, :3].T @ np.array([0.0, 0.0, -cand.hang])
    w, fl = gripper_half_width, finger_length
    points = [("tcp", (0.0, 0.0, 0.0)), ("tcp", (w, 0.0, 0.0)), ("tcp", (-w, 0.0, 0.0)), ("tcp", (w, 0.0, -fl)),
              ("tcp", (-w, 0.0, -fl)), ("tool0", (0.0, 0.0, 0.0)), ("tcp", tuple(down))]
    p = model.point_positions(qs, points)
    ground = truth.true_height_excluding(p[..., 0], p[..., 1], cand.object_index)
    gap = p[..., 2] - ground
    clearance = float(gap.min())
    if clearance < -CLEAR_TOL:
        k = np.unravel_index(np.argmin(gap), gap.shape)
        failures.append(f"{points[k[1]]} {-clearance * 1000:.1f} mm into the true geometry at sample {k[0]}")
    grasp = cand.matrix()
    place = pose_to_matrix(truth.place_pose)
    se = _set_error(tcp0, grasp, 0, grasp_limit)
    ge = _set_error(model.fk(q[-1]), place, 2, place_limit)
    if se[0] > POS_TOL or se[1] > ANGLE_TOL:
        failures.append(f"start {se[0] * 1000:.2f} mm / {np.rad2deg(se[1]):.2f} deg from the grasp set")
    if ge[0] > POS_TOL or ge[1] > ANGLE_TOL:
        failures.append(f"end {ge[0] * 1000:.2f} mm / {np.rad2deg(ge[1]):.2f} deg from the place set")
    if gripper_boxes is None:
        from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES

        gripper_boxes = np.array(DEFAULT_GRIPPER_BOXES)
    failures += verify_robot(truth, candidate, q, v, t_step, model, gripper_boxes).failures
    return TruthReport(not failures, tuple(failures), vr, ar, clearance, se, ge)


CONTACT_TOL = 0.001  # m of penetration taken as touching (the held object rests on the bin floor at the grasp)


@dataclass(frozen=True)
class RobotTruthReport:
    ok: bool
    failures: tuple[str, ...] = ()


def _solid_tf(box):  # -> coal.Transform3s
    import coal

    return coal.Transform3s(box.rotation, np.asarray(box.centre, dtype=float))


def verify_robot(truth: SceneTruth, candidate: int, q: np.ndarray, v: np.ndarray, t_step: float,
                 model: RobotModel, gripper_boxes: np.ndarray, samples: int = SAMPLES) -> RobotTruthReport:
    """The whole robot against the true solids at the controller's interpolation of waypoints q, v (H+1, n):
    every arm link's collision mesh (shoulder to wrist 3, from the URDF) must not touch, the gripper's boxes
    (TCP frame) and the true held object (the candidate's box, fixed to the TCP from the start) must not meet
    by more than CONTACT_TOL, the table, the bins or the other objects (coal, exact)."""
    import coal

    from gomp_ros.core.collision import ARM_LINKS, coal_mesh, collision_meshes

    pos, _, _ = _hermite(q, v, t_step, np.arange(samples + 1) / samples)
    qs = pos.reshape(-1, q.shape[1])
    cand = truth.candidates[candidate]
    held = truth.objects[cand.object_index]
    solids = [b for b in truth.solids if b is not held]
    names = [f"pick bin part {k}" for k in range(5)] + [f"place bin part {k}" for k in range(5)] + \
        [f"object {k}" for k in range(len(truth.objects))]
    names = [n for b, n in zip(truth.solids, names, strict=True) if b is not held]
    bodies = []  # (name, frame, shape, placement (4, 4) in the frame, corners (V, 3) in the frame)
    for mesh in collision_meshes(str(model.urdf_path), ARM_LINKS):
        bodies.append((mesh.link, mesh.link, coal_mesh(mesh.vertices, mesh.faces), np.eye(4), mesh.vertices))
    for k, box in enumerate(np.asarray(gripper_boxes, dtype=float).reshape(-1, 6)):
        t = np.eye(4)
        t[:3, 3] = box[:3]
        half = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * box[3:] / 2 + box[:3]
        bodies.append((f"gripper box {k}", "tcp", coal.Box(*box[3:]), t, half))
    held_in_tcp = np.linalg.inv(model.fk(q[0])) @ np.block([[held.rotation, np.array(held.centre)[:, None]],
                                                          [np.zeros((1, 3)), np.ones((1, 1))]])
    half = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.array(held.size) / 2
    bodies.append(("held object", "tcp", coal.Box(*held.size), held_in_tcp,
                   half @ held_in_tcp[:3, :3].T + held_in_tcp[:3, 3]))
    shapes = [(coal.Box(*s.size), _solid_tf(s), np.asarray(s.centre), 0.5 * float(np.linalg.norm(s.size)))
              for s in solids]
    touching = coal.CollisionRequest()  # boxes: a contact within CONTACT_TOL is no collision
    touching.security_margin = -CONTACT_TOL
    exact = coal.CollisionRequest()  # meshes (coal has no negative margin for them): any contact is one
    failures: list[str] = []
    poses = {f: model.frame_poses(qs, f) for f in {b[1] for b in bodies}}
    dt = t_step / samples
    for name, frame, shape, placement, corners in bodies:
        request = exact if isinstance(shape, coal.BVHModelOBBRSS) else touching
        world = poses[frame] @ placement
        low = np.einsum("sj,vj->sv", poses[frame][:, 2, :3], corners) + poses[frame][:, 2, 3:4]
        if low.min() < -CONTACT_TOL:
            failures.append(f"the {name} goes {1000 * -low.min():.1f} mm below the table at t="
                            f"{int(np.argmin(low.min(axis=1))) * dt:.3f} s")
        c_local = corners.mean(axis=0)
        radius = float(np.linalg.norm(corners - c_local, axis=1).max())
        centre = np.einsum("sij,j->si", poses[frame][:, :3, :3], c_local) + poses[frame][:, :3, 3]
        for (solid, tf, s_centre, s_radius), solid_name in zip(shapes, names, strict=True):
            for s in np.nonzero(np.linalg.norm(centre - s_centre, axis=1) < radius + s_radius)[0]:
                result = coal.CollisionResult()
                if coal.collide(shape, coal.Transform3s(world[s, :3, :3], world[s, :3, 3]), solid, tf, request,
                                result):
                    failures.append(f"the {name} hits the {solid_name} at t={s * dt:.3f} s")
                    break
    return RobotTruthReport(not failures, tuple(failures))
