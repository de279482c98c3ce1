"""Check a planned trajectory against a generated scene's ground truth (for tests and the benchmark).

Independent of the planner's own model: the true solids instead of the depth image, the picked object's
real size, the robot's own collision meshes, and the tolerances of an acceptance check: limits as the
controller interpolates within 2% (velocity) and 10% (acceleration), the fingers' points clear of the true
geometry within 5 mm, every arm link's mesh clear of every true solid and the table (coal, exact), the
gripper's boxes and the true held object within CONTACT_TOL, start and end within 2 mm and 2 degrees of
their pose sets.
"""

from __future__ import annotations

import functools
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


def _limits(q: np.ndarray, v: np.ndarray, t_step: float, v_max: np.ndarray, a_max: np.ndarray,
            failures: list[str]) -> tuple[np.ndarray, float, float]:
    """The controller's interpolation of q, v (H+1, n): positions (H, SAMPLES + 1, n) and the largest velocity
    and acceleration against their limits; a failure for each over its tolerance."""
    pos, vel, acc = _hermite(q, v, t_step, np.arange(SAMPLES + 1) / SAMPLES)
    vr = float(np.max(np.abs(vel) / v_max))
    ar = float(np.max(np.abs(acc) / a_max))
    if vr > VEL_TOL:
        failures.append(f"velocity {vr:.3f}x the limit")
    if ar > ACC_TOL:
        failures.append(f"acceleration {ar:.3f}x the limit")
    return pos, vr, ar


def _finger_points(w: float, finger_length: float) -> list[tuple[str, tuple[float, float, float]]]:
    """The gripper's points checked against the true heights: TCP, fingertips ``w`` m either side, the fingers'
    roots ``finger_length`` m above them, the flange."""
    fl = finger_length
    return [("tcp", (0.0, 0.0, 0.0)), ("tcp", (w, 0.0, 0.0)), ("tcp", (-w, 0.0, 0.0)), ("tcp", (w, 0.0, -fl)),
            ("tcp", (-w, 0.0, -fl)), ("tool0", (0.0, 0.0, 0.0))]


def _gripper(gripper_boxes: np.ndarray | None) -> np.ndarray:
    """The gripper's boxes, the planner's ``robot.gripper_boxes`` default when None."""
    if gripper_boxes is not None:
        return gripper_boxes
    from gomp_ros.core.params import DEFAULT_GRIPPER_BOXES

    return np.array(DEFAULT_GRIPPER_BOXES)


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
    pos, vr, ar = _limits(q, v, t_step, v_max, a_max, failures)
    if np.any(v[-1] != 0.0):
        failures.append("final velocity not zero")
    qs = pos.reshape(-1, q.shape[1])
    cand = truth.candidates[candidate]
    tcp0 = model.fk(q[0])
    down = tcp0[:3, :3].T @ np.array([0.0, 0.0, -cand.hang])
    points = [*_finger_points(gripper_half_width, finger_length), ("tcp", tuple(down))]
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
    failures += verify_robot(truth, candidate, q, v, t_step, model, _gripper(gripper_boxes)).failures
    return TruthReport(not failures, tuple(failures), vr, ar, clearance, se, ge)


LINE_TOL = 0.002  # m, the descent's TCP from the approach line
SPEED_TOL = 1.02  # the descent's TCP speed against planner.approach_speed


def verify_approach(truth: SceneTruth, candidate: int, q: np.ndarray, v: np.ndarray, t_step: float,
                    descent_start: float, q_grasp: np.ndarray, q_start: np.ndarray, model: RobotModel,
                    v_max: np.ndarray, a_max: np.ndarray, approach_speed: float, grasp_limit: float,
                    gripper_half_width: float = 0.045,
                    finger_length: float = 0.05, gripper_boxes: np.ndarray | None = None) -> TruthReport:
    """Check the approach q, v (H+1, n) planned for ``candidate`` against the truth: limits as interpolated,
    starting exactly at ``q_start`` and ending exactly at ``q_grasp`` (the transport's first point) at rest,
    the TCP at the end on the candidate's grasp axis within POS_TOL; from ``descent_start`` s on, the TCP
    within LINE_TOL of the grasp's approach line and no faster than ``approach_speed``; the fingers' points
    over the true heights (the candidate's object counts until the descent, where the open jaws go down
    around it); the whole robot, nothing held, against every true solid (``verify_robot``)."""
    failures: list[str] = []
    pos, vr, ar = _limits(q, v, t_step, v_max, a_max, failures)
    if np.any(v[0] != 0.0) or np.any(v[-1] != 0.0):
        failures.append("not at rest at both ends")
    if not np.array_equal(q[-1], q_grasp):
        failures.append("it does not end exactly at the transport's first point")
    if not np.array_equal(q[0], q_start):
        failures.append("it does not start exactly at the start state")
    cand = truth.candidates[candidate]
    grasp = cand.matrix()
    end = model.fk(q[-1])
    ge = _set_error(end, grasp, 0, grasp_limit)
    if ge[0] > POS_TOL or ge[1] > ANGLE_TOL:
        failures.append(f"end {ge[0] * 1000:.2f} mm / {np.rad2deg(ge[1]):.2f} deg from the grasp set")
    qs = pos.reshape(-1, q.shape[1])
    dt = t_step / SAMPLES
    times = (np.arange(q.shape[0] - 1)[:, None] + np.arange(SAMPLES + 1)[None] / SAMPLES).reshape(-1) * t_step
    points = _finger_points(gripper_half_width, finger_length)
    p = model.point_positions(qs, points)
    down = times >= descent_start - 1e-9
    ground = np.where(down[:, None], truth.true_height_excluding(p[..., 0], p[..., 1], cand.object_index),
                      truth.true_height(p[..., 0], p[..., 1]))
    gap = p[..., 2] - ground
    clearance = float(gap.min())
    if clearance < -CLEAR_TOL:
        k = np.unravel_index(np.argmin(gap), gap.shape)
        failures.append(f"{points[k[1]]} {-clearance * 1000:.1f} mm into the true geometry at t={times[k[0]]:.3f} s")
    tcp = p[down, 0]
    axis = end[:3, 2]
    off = tcp - end[:3, 3]
    line = float(np.linalg.norm(off - np.outer(off @ axis, axis), axis=1).max()) if len(tcp) else 0.0
    if line > LINE_TOL:
        failures.append(f"the descent leaves the approach line by {line * 1000:.1f} mm")
    speed = float((np.linalg.norm(np.diff(tcp, axis=0), axis=1) / dt).max()) if len(tcp) > 1 else 0.0
    if speed > SPEED_TOL * approach_speed:
        failures.append(f"the descent's TCP moves at {speed:.3f} m/s (approach speed {approach_speed} m/s)")
    failures += verify_robot(truth, candidate, q, v, t_step, model, _gripper(gripper_boxes), holding=False).failures
    return TruthReport(not failures, tuple(failures), vr, ar, clearance, (0.0, 0.0), ge,
                       extra={"line": line, "descent_speed": speed})


CONTACT_TOL = 0.001  # m of penetration taken as touching (the held object rests on the bin floor at the grasp)


@dataclass(frozen=True)
class RobotTruthReport:
    ok: bool
    failures: tuple[str, ...] = ()


_CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)


def box_corners(size, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(8, 3) the corners of an axis-aligned box of ``size`` (3,) m about ``centre`` (3,), in its own frame."""
    return _CUBE * np.asarray(size, dtype=float) / 2 + np.asarray(centre, dtype=float)


def robot_bodies(model: RobotModel, gripper_boxes: np.ndarray) -> tuple[tuple, tuple]:
    """The robot's bodies for the exact checks, the arm's links and the gripper's boxes (TCP frame) apart, each
    as (name, frame, coal shape, placement (4, 4) in the frame, corners (V, 3) in the frame): built once per
    robot and gripper (coal's meshes take a while to build; the checks only read them)."""
    boxes = np.asarray(gripper_boxes, dtype=float).reshape(-1, 6)
    return _robot_bodies(model.description, model.prefix, boxes.tobytes())


@functools.lru_cache(maxsize=4)
def _robot_bodies(description, prefix: str, boxes: bytes) -> tuple[tuple, tuple]:
    import coal

    from gomp_ros.core.collision import ARM_LINKS, coal_mesh, collision_meshes

    arm = tuple((m.link, m.link, coal_mesh(m.vertices, m.faces), np.eye(4), m.vertices)
                for m in collision_meshes(description, ARM_LINKS, prefix))
    gripper = []
    for k, box in enumerate(np.frombuffer(boxes, dtype=float).reshape(-1, 6)):
        t = np.eye(4)
        t[:3, 3] = box[:3]
        gripper.append((f"gripper box {k}", "tcp", coal.Box(*box[3:]), t, box_corners(box[3:], box[:3])))
    return arm, tuple(gripper)


def _solid_tf(box):  # -> coal.Transform3s
    import coal

    return coal.Transform3s(box.rotation, np.asarray(box.centre, dtype=float))


def verify_robot(truth: SceneTruth, candidate: int, q: np.ndarray, v: np.ndarray, t_step: float,
                 model: RobotModel, gripper_boxes: np.ndarray, samples: int = SAMPLES,
                 holding: bool = True) -> RobotTruthReport:
    """The whole robot against the true solids at the controller's interpolation of waypoints q, v (H+1, n):
    every arm link's collision mesh (shoulder to wrist 3, from the URDF) must not touch, the gripper's boxes
    (TCP frame) and the true held object (the candidate's box, fixed to the TCP from the start) must not meet
    by more than CONTACT_TOL, the table, the bins or the other objects (coal, exact). Without ``holding`` (the
    approach) nothing is held and the candidate's object is one of the solids."""
    import coal

    pos, _, _ = _hermite(q, v, t_step, np.arange(samples + 1) / samples)
    qs = pos.reshape(-1, q.shape[1])
    cand = truth.candidates[candidate]
    held = truth.objects[cand.object_index]
    solids = [b for b in truth.solids if b is not held or not holding]
    names = [*truth.pick_bin.solid_names("pick bin"), *truth.place_bin.solid_names("place bin"),
             *(f"object {k}" for k in range(len(truth.objects)))]
    names = [n for b, n in zip(truth.solids, names, strict=True) if b is not held or not holding]
    arm, gripper = robot_bodies(model, gripper_boxes)
    bodies = [*arm, *gripper]
    if holding:
        held_in_tcp = np.linalg.inv(model.fk(q[0])) @ np.block([[held.rotation, np.array(held.centre)[:, None]],
                                                              [np.zeros((1, 3)), np.ones((1, 1))]])
        bodies.append(("held object", "tcp", coal.Box(*held.size), held_in_tcp,
                       box_corners(held.size) @ held_in_tcp[:3, :3].T + held_in_tcp[:3, 3]))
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


JAW_SPARE = 0.003  # m the object keeps from each open jaw
FINGER_KEEP = 0.015  # m the fingertips keep from every other solid
ARM_KEEP = 0.005  # m the arm's meshes keep from every solid and the table
BODY_KEEP = 0.010  # m the gripper's body keeps from every solid and the table
ROTATION_STEP = np.deg2rad(2.5)  # grasp rotations tried


@dataclass(frozen=True)
class TakeableReport:
    """Whether the robot can take a candidate, by the ground truth: ok, why not (``reason``), and where it
    can (the grasp rotation, rad, and the configuration (n,) rad)."""

    ok: bool
    reason: str = ""
    rotation: float = 0.0
    q: np.ndarray | None = None


def _box_distance(points: np.ndarray, box) -> np.ndarray:
    """(N,) m from points (N, 3) to a solid ``Box`` (0 inside)."""
    local = (points - np.asarray(box.centre)) @ box.rotation
    out = np.maximum(np.abs(local) - np.asarray(box.size) / 2, 0.0)
    return np.linalg.norm(out, axis=1)


def takeable(truth: SceneTruth, candidate: int, model: RobotModel, grasp_limit: float,
             gripper_half_width: float = 0.045, gripper_boxes: np.ndarray | None = None,
             step: float = ROTATION_STEP) -> TakeableReport:
    """Whether the robot can take ``candidate`` at all, by the exact ground truth at the pick: the object fits
    between the open jaws with JAW_SPARE to spare, both fingertips keep FINGER_KEEP from every other solid,
    and at some grasp rotation within ``grasp_limit`` (sampled every ``step`` rad, smallest first) and some
    IK branch within the joint limits every arm link's collision mesh keeps ARM_KEEP and the gripper's body
    (``gripper_boxes``, TCP frame; default the planner's default) BODY_KEEP from every solid other than the
    held object and from the table (coal's exact distances). The shoulder link, which turns in place on the
    base, is not held to the table."""
    import coal

    from gomp_ros.core.geometry import invert_transform
    from gomp_ros.core.ik import kinematics_for

    cand = truth.candidates[candidate]
    if cand.width + 2 * JAW_SPARE > 2 * gripper_half_width:
        return TakeableReport(False, f"the object is {1000 * cand.width:.1f} mm wide, the open jaws "
                                     f"{2000 * gripper_half_width:.1f} mm")
    held = truth.objects[cand.object_index]
    solids = [b for b in truth.solids if b is not held]
    grasp = cand.matrix()
    tips = grasp[:3, 3] + np.outer([gripper_half_width, -gripper_half_width], grasp[:3, 0])
    near = min((float(_box_distance(tips, s).min()) for s in solids), default=np.inf)
    if near < FINGER_KEEP:
        return TakeableReport(False, f"a fingertip is {1000 * near:.1f} mm from a solid")
    arm, gripper = robot_bodies(model, _gripper(gripper_boxes))
    bodies = [*((*b, ARM_KEEP) for b in arm), *((*b, BODY_KEEP) for b in gripper)]
    shapes = [(coal.Box(*s.size), _solid_tf(s), np.asarray(s.centre), 0.5 * float(np.linalg.norm(s.size)))
              for s in solids]
    request = coal.DistanceRequest()
    kin = kinematics_for(model)
    to_tool0 = invert_transform(model.tcp_offset)
    n = int(np.floor(grasp_limit / step + 1e-9)) if grasp_limit > 0 else 0
    angles = sorted((k * step for k in range(-n, n + 1)), key=lambda a: (abs(a), a))
    worst = ""
    deepest = -np.inf
    for a in angles:
        pose = grasp.copy()
        pose[:3, :3] = grasp[:3, :3] @ rot_x(a)
        branches = kin.ik_branches(pose @ to_tool0)
        for q in branches:
            q = (q + np.pi) % (2 * np.pi) - np.pi
            if np.any(q < model.q_min - 1e-9) or np.any(q > model.q_max + 1e-9):
                continue
            short, why = _config_margin(model, q, bodies, shapes, request)
            if short <= 0.0:
                return TakeableReport(True, "", float(a), q)
            if -short > deepest:
                deepest, worst = -short, why
    return TakeableReport(False, f"at every grasp rotation and IK branch the robot is too near the cell "
                                 f"(at best {worst})" if worst else "no IK solution within the joint limits")


def _config_margin(model: RobotModel, q: np.ndarray, bodies: list, shapes: list, request) -> tuple[float, str]:
    """How far (m) the robot at configuration q is inside its keep-out distances (<= 0: clear), and words for
    the worst body."""
    import coal

    worst, why = -np.inf, ""
    for name, frame, shape, placement, corners, keep in bodies:
        at = model.frame_poses(q[None], frame)[0]  # (the corners are in the frame, the shape at its placement)
        pose = at @ placement
        if frame != "shoulder_link":
            low = float((corners @ at[:3, :3].T + at[:3, 3])[:, 2].min())
            if keep - low > worst:
                worst, why = keep - low, f"the {name} {1000 * low:.1f} mm above the table"
        c_local = corners.mean(axis=0)
        radius = float(np.linalg.norm(corners - c_local, axis=1).max())
        centre = at[:3, :3] @ c_local + at[:3, 3]
        tf = coal.Transform3s(pose[:3, :3], pose[:3, 3])
        for solid, s_tf, s_centre, s_radius in shapes:
            if np.linalg.norm(centre - s_centre) > radius + s_radius + keep:
                continue
            d = coal.distance(shape, tf, solid, s_tf, request, coal.DistanceResult())
            if keep - d > worst:
                worst, why = keep - d, f"the {name} {1000 * d:.1f} mm from a solid"
        if worst > 0.0:
            return worst, why
    return worst, why
