"""The robot's collision geometry: the arm's links from the URDF's collision meshes, the gripper's body from
``robot.gripper_boxes`` (boxes in the TCP frame).

Two views of it. ``SphereModel`` is the planner's: two-level spheres (``spherefit``) fitted to the same meshes
by ``tools/fit_spheres.py`` and stored next to this module (``data/ur5_spheres.npz``), plus the gripper's boxes
covered the same way when the configuration is built. ``collision_meshes`` gives the check the meshes
themselves (vertices and faces in each link's frame, as pinocchio loads them with coal).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gomp_ros.core.description import DescriptionError, RobotDescription, bundled
from gomp_ros.core.geometry import FloatArray
from gomp_ros.core.spherefit import Ball, assign, box_triangles, cover, mesh_triangles, surface_points

ARM_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
#: The links the planner's spheres cover: the shoulder turns in place on the base at a fixed height (what is
#: under it cannot be avoided by moving), so only the check looks at it.
PLANNED_LINKS = ARM_LINKS[1:]
GRIPPER = "gripper"  # the label of the gripper's spheres
TCP_FRAME = "tcp"
DELTA = 0.007  # m, radius of the fine spheres: every point of the surface within it of a fine centre
ARM_BALL_RADIUS = 0.1  # m, largest coarse ball of an arm link
GRIPPER_BALL_RADIUS = 0.05  # m, largest coarse ball of the gripper (it is nearest the bin's contents)
GROUP_RADIUS = 0.02  # m, largest group of fine spheres within a ball
DATA_DIR = Path(__file__).resolve().parent / "data"
UR5_SPHERES = DATA_DIR / "ur5_spheres.npz"
FORMAT = "gomp_spheres/1"
CACHE_ENV = "GOMP_ROS_CACHE_DIR"  # where fitted spheres are kept (default ~/.cache/gomp_ros)
log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SphereModel:
    """Coarse balls, each holding groups of fine spheres, on frames of the robot model.

    frames, labels: (B,) the frame each ball is fixed to and what it covers (a link name or ``"gripper"``).
    centres (B, 3) m in those frames, radii (B,) m. Ball b holds the groups ``group_start[b]:group_start[b + 1]``
    (group_centres (G, 3), group_radii (G,), in ball b's frame); group g holds the fine spheres
    ``fine[fine_start[g]:fine_start[g + 1]]`` (F, 3), every one of radius ``delta`` m. Every fine sphere lies
    whole in its group and in its ball (a group, the enclosing ball of some of a ball's fine spheres, may stick
    out of that ball).
    """

    frames: tuple[str, ...]
    labels: tuple[str, ...]
    centres: FloatArray
    radii: FloatArray
    group_start: np.ndarray
    group_centres: FloatArray
    group_radii: FloatArray
    fine_start: np.ndarray
    fine: FloatArray
    delta: float

    def __post_init__(self) -> None:
        b, g = len(self.frames), len(self.group_radii)
        if (self.centres.shape != (b, 3) or self.radii.shape != (b,) or self.group_start.shape != (b + 1,)
                or len(self.labels) != b or self.group_centres.shape != (g, 3) or self.group_start[-1] != g
                or self.fine_start.shape != (g + 1,) or self.fine.ndim != 2 or self.fine.shape[1] != 3
                or self.fine_start[-1] != len(self.fine)):
            raise ValueError("inconsistent sphere model arrays")

    @property
    def n_balls(self) -> int:
        return len(self.frames)

    def group_owner(self) -> np.ndarray:
        """(G,) the ball of each group."""
        return np.repeat(np.arange(self.n_balls), np.diff(self.group_start))

    def fine_owner(self) -> np.ndarray:
        """(F,) the ball of each fine sphere."""
        return self.group_owner()[np.repeat(np.arange(len(self.group_radii)), np.diff(self.fine_start))]

    def fine_points(self) -> tuple[tuple[str, tuple[float, float, float]], ...]:
        """Every fine sphere's centre as a body point (frame, offset), ball by ball."""
        return tuple((self.frames[b], (float(p[0]), float(p[1]), float(p[2])))
                     for b, p in zip(self.fine_owner(), self.fine, strict=True))

    def __add__(self, other: SphereModel) -> SphereModel:
        if other.delta != self.delta:
            raise ValueError("sphere models with different fine radii cannot be joined")
        return SphereModel(self.frames + other.frames, self.labels + other.labels,
                           np.concatenate([self.centres, other.centres]), np.concatenate([self.radii, other.radii]),
                           np.concatenate([self.group_start, other.group_start[1:] + self.group_start[-1]]),
                           np.concatenate([self.group_centres, other.group_centres]),
                           np.concatenate([self.group_radii, other.group_radii]),
                           np.concatenate([self.fine_start, other.fine_start[1:] + self.fine_start[-1]]),
                           np.concatenate([self.fine, other.fine]), self.delta)


def _model(frame: str, label: str, fine: FloatArray, balls: Sequence[Ball], delta: float) -> SphereModel:
    """One frame's sphere model: the fine spheres given to the balls that hold them, grouped within each."""
    owner = assign(fine, delta, tuple(balls))
    keep = [b for b in range(len(balls)) if (owner == b).any()]  # a ball that holds no fine sphere covers nothing
    group_start, g_centres, g_radii, fine_start, ordered = [0], [], [], [0], []
    for b in keep:
        mine = fine[owner == b]
        groups = cover(mine, delta, GROUP_RADIUS)
        member = assign(mine, delta, groups)
        for g, grp in enumerate(groups):
            pts = mine[member == g]
            if len(pts):
                ordered.append(pts)
                g_centres.append(grp.centre)
                g_radii.append(grp.radius)
                fine_start.append(fine_start[-1] + len(pts))
        group_start.append(len(g_radii))
    return SphereModel((frame,) * len(keep), (label,) * len(keep),
                       np.array([balls[b].centre for b in keep]).reshape(-1, 3),
                       np.array([balls[b].radius for b in keep]), np.array(group_start, dtype=np.int64),
                       np.array(g_centres).reshape(-1, 3), np.array(g_radii), np.array(fine_start, dtype=np.int64),
                       np.concatenate(ordered), delta)


def fit_solid(frame: str, label: str, tris: FloatArray, max_radius: float, delta: float = DELTA) -> SphereModel:
    """The sphere model of one closed surface (T, 3, 3) m in ``frame``."""
    fine = surface_points(tris, delta)
    return _model(frame, label, fine, cover(fine, delta, max_radius), delta)


def gripper_spheres(boxes: FloatArray, delta: float = DELTA) -> SphereModel | None:
    """The sphere model of the gripper's boxes (K, 6) (centre xyz, size xyz, m, in the TCP frame); None when
    there are none. A box's faces carry square grids of fine centres no farther than delta sqrt(2) apart, so
    every point of a face is within delta of one."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 6)
    models = []
    for box in boxes:
        fine = box_surface_grid(box[:3], box[3:], delta)
        balls = cover(fine, delta, GRIPPER_BALL_RADIUS)
        models.append(_model(TCP_FRAME, GRIPPER, fine, balls, delta))
    return functools.reduce(lambda a, b: a + b, models) if models else None


def box_surface_grid(centre: FloatArray, size: FloatArray, delta: float) -> FloatArray:
    """(N, 3) grids on the six faces of a box, spaced at most delta sqrt(2) (each point of a face within delta
    of a grid point), corners and edges included, each point once (the faces in order: x, y, z, each - then +;
    a face leaves out the edges an earlier one has: the y faces the x edges, the z faces both)."""
    h = 0.5 * np.asarray(size, dtype=float)
    ticks = [np.linspace(-h[a], h[a], max(2, int(np.ceil(2 * h[a] / (delta * np.sqrt(2)))) + 1)) for a in range(3)]
    flat = bool(np.any(h < 1e-6))  # (a flat box's two faces along that axis are one: the repeats are dropped)
    pts = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        tu = ticks[u] if u > axis or flat else ticks[u][1:-1]
        tv = ticks[v] if v > axis or flat else ticks[v][1:-1]
        uu, vv = np.meshgrid(tu, tv, indexing="ij")
        for side in (-1.0, 1.0):
            p = np.empty((uu.size, 3))
            p[:, axis], p[:, u], p[:, v] = side * h[axis], uu.ravel(), vv.ravel()
            pts.append(p)
    pts = np.concatenate(pts)
    if flat:
        _, first = np.unique(row_keys(np.round(pts * 1e6).astype(np.int64)), return_index=True)
        pts = pts[np.sort(first)]
    return pts + np.asarray(centre, dtype=float)


def row_keys(rows: np.ndarray) -> np.ndarray:
    """(N,) int64, one integer per row of the integers rows (N, 3), ordered as the rows are
    lexicographically: a 1-D ``np.unique`` of them does what one of the rows (``axis=0``) does, faster."""
    r = rows - rows.min(axis=0)
    span = r.max(axis=0) + 1
    return (r[:, 0] * span[1] + r[:, 1]) * span[2] + r[:, 2]


def gripper_triangles(boxes: FloatArray) -> FloatArray:
    """(12 K, 3, 3) the faces of the gripper's boxes (K, 6) in the TCP frame."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 6)
    return np.concatenate([box_triangles(b[:3], b[3:]) for b in boxes]) if len(boxes) else np.zeros((0, 3, 3))


# --- the URDF's collision meshes ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LinkMesh:
    """A link's collision mesh in the link's own frame: vertices (V, 3) m, faces (F, 3), and the SHA-256 of the
    mesh file (what the stored spheres were fitted to)."""

    link: str
    vertices: FloatArray
    faces: np.ndarray
    source: str
    sha256: str

    @property
    def triangles(self) -> FloatArray:
        return mesh_triangles(self.vertices, self.faces)


def collision_meshes(description: RobotDescription, links: tuple[str, ...] = ARM_LINKS, prefix: str = ""
                     ) -> tuple[LinkMesh, ...]:
    """The collision meshes of ``links`` (named ``prefix`` + link in the description) from the description
    (pinocchio's ``buildGeomFromUrdfString``, coal's loader, ``package://`` through ``description.package_dirs``),
    each moved into its link's frame; DescriptionError when a link has none, is not a mesh or its file does
    not load."""
    where = description.origin or "the description"
    found = _link_meshes(description, prefix)
    out = []
    for link in links:
        mesh = found.get(link)
        if mesh is None:
            raise DescriptionError(f"link {prefix + link!r} has no collision geometry in {where}")
        if isinstance(mesh, str):
            raise DescriptionError(mesh)
        out.append(mesh)
    return tuple(out)


@functools.lru_cache(maxsize=8)
def _link_meshes(description: RobotDescription, prefix: str) -> dict[str, LinkMesh | str]:
    """Every link's collision mesh (by its name without ``prefix``), or why it is not one; loaded once."""
    import pinocchio as pin

    where = description.origin or "the description"
    model = pin.buildModelFromXML(description.xml)
    try:
        geom = pin.buildGeomFromUrdfString(model, description.xml, pin.COLLISION,
                                           package_dirs=description.package_dirs())
    except (RuntimeError, ValueError) as exc:
        raise DescriptionError(f"the collision meshes of {where} do not load: {exc}") from exc
    by_link: dict[str, list] = {}
    for g in geom.geometryObjects:
        name = model.frames[g.parentFrame].name
        if name.startswith(prefix):
            by_link.setdefault(name[len(prefix):], []).append(g)
    out: dict[str, LinkMesh | str] = {}
    for link, objs in by_link.items():
        verts, faces = [], []
        digest = hashlib.sha256()
        for g in objs:
            mesh = g.geometry
            if not hasattr(mesh, "vertices"):
                out[link] = f"link {prefix + link!r}: collision geometry {g.name!r} in {where} is not a mesh"
                break
            v = np.asarray(mesh.vertices(), dtype=float) * np.asarray(g.meshScale, dtype=float)
            # geometry placements are in the parent joint's frame; the link frame's too
            to_link = model.frames[g.parentFrame].placement.inverse() * g.placement
            v = v @ to_link.rotation.T + to_link.translation
            f = np.array([[mesh.tri_indices(i)[k] for k in range(3)] for i in range(mesh.num_tris)], dtype=np.int64)
            faces.append(f + sum(len(x) for x in verts))
            verts.append(v)
            path = Path(g.meshPath)
            digest.update(path.read_bytes() if path.is_file() else g.meshPath.encode())
        else:
            out[link] = LinkMesh(link, np.concatenate(verts), np.concatenate(faces),
                                 ", ".join(g.meshPath for g in objs), digest.hexdigest())
    return out


def coal_mesh(vertices: FloatArray, faces: np.ndarray):  # -> coal.BVHModelOBBRSS
    """A coal BVH of a triangle mesh (vertices (V, 3) m, faces (F, 3)), for exact collision tests."""
    import coal

    verts = coal.StdVec_Vec3s()
    verts.extend(np.asarray(v, dtype=float) for v in vertices)
    tris = coal.StdVec_Triangle()
    tris.extend(coal.Triangle(int(a), int(b), int(c)) for a, b, c in faces)
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(faces), len(vertices))
    bvh.addSubModel(verts, tris)
    bvh.endModel()
    return bvh


def fit_arm(description: RobotDescription, links: tuple[str, ...] = PLANNED_LINKS, delta: float = DELTA,
            max_radius: float = ARM_BALL_RADIUS, prefix: str = "") -> tuple[SphereModel, tuple[LinkMesh, ...]]:
    """The arm's sphere model fitted to the description's collision meshes (slow: seconds per link), and the
    meshes."""
    meshes = collision_meshes(description, links, prefix)
    models = [fit_solid(m.link, m.link, m.triangles, max_radius, delta) for m in meshes]
    return functools.reduce(lambda a, b: a + b, models), meshes


def geometry_key(meshes: Sequence[LinkMesh], delta: float = DELTA, max_radius: float = ARM_BALL_RADIUS) -> str:
    """Hex SHA-256 of what a fit depends on: each link's name, mesh (vertices and faces in the link's frame: the
    mesh files, their scale and placement in the description), and the fitting's sizes and format."""
    digest = hashlib.sha256(f"{FORMAT} {delta!r} {max_radius!r} {GROUP_RADIUS!r}".encode())
    for m in meshes:
        digest.update(m.link.encode())
        # (rounded to 0.1 µm: loading and placing a mesh may round differently on another CPU)
        digest.update(np.ascontiguousarray(np.round(m.vertices, 7) + 0.0, dtype=float).tobytes())
        digest.update(np.ascontiguousarray(m.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()


def save_spheres(path: Path, model: SphereModel, meshes: Sequence[LinkMesh], urdf_name: str) -> None:
    """Write a sphere model and what it was fitted to (mesh file hashes, ``geometry_key``) as a compressed .npz
    (written beside and renamed: a reader never sees half a file)."""
    _write_npz(path, np.savez_compressed, format=np.array(FORMAT), urdf=np.array(urdf_name),
               frames=np.array(model.frames), labels=np.array(model.labels), centres=model.centres, radii=model.radii,
               group_start=model.group_start, group_centres=model.group_centres, group_radii=model.group_radii,
               fine_start=model.fine_start, fine=model.fine, delta=np.array(model.delta),
               mesh_links=np.array([m.link for m in meshes]), mesh_sha256=np.array([m.sha256 for m in meshes]),
               key=np.array(geometry_key(meshes)))


def _write_npz(path: Path, save: Callable[..., None], **arrays: np.ndarray) -> None:
    """``save`` (``np.savez`` or ``np.savez_compressed``) the arrays beside ``path``, then rename it there: a
    reader (another worker, another start) never sees half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    save(tmp, **arrays)
    os.replace(tmp, path)


@functools.lru_cache(maxsize=4)
def load_spheres(path: Path = UR5_SPHERES) -> SphereModel:
    """The stored sphere model (``save_spheres``); ValueError when the file is not one."""
    try:
        with np.load(path, allow_pickle=False) as d:
            if str(d["format"]) != FORMAT:
                raise ValueError(f"{path} is not a {FORMAT} file")
            return SphereModel(tuple(str(f) for f in d["frames"]), tuple(str(x) for x in d["labels"]),
                               d["centres"].astype(float), d["radii"].astype(float),
                               d["group_start"].astype(np.int64), d["group_centres"].astype(float),
                               d["group_radii"].astype(float), d["fine_start"].astype(np.int64),
                               d["fine"].astype(float), float(d["delta"]))
    except (OSError, KeyError) as exc:
        raise ValueError(f"cannot read the sphere model {path}: {exc}") from exc


def stored_mesh_hashes(path: Path = UR5_SPHERES) -> dict[str, str]:
    """Per link, the SHA-256 of the mesh the stored spheres were fitted to."""
    with np.load(path, allow_pickle=False) as d:
        return dict(zip((str(x) for x in d["mesh_links"]), (str(x) for x in d["mesh_sha256"]), strict=True))


def stored_key(path: Path) -> str:
    """The ``geometry_key`` a stored sphere model was fitted for ("" when it has none or cannot be read)."""
    try:
        with np.load(path, allow_pickle=False) as d:
            return str(d["key"]) if "key" in d.files else ""
    except (OSError, ValueError):
        return ""


def cache_root() -> Path:
    """Where what is built from a robot's meshes is kept: ``$GOMP_ROS_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/gomp_ros`` (default ``~/.cache/gomp_ros``)."""
    root = os.environ.get(CACHE_ENV) or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gomp_ros"
    return Path(root)


def cache_dir() -> Path:
    """Where fitted sphere models are kept (``cache_root()/spheres``)."""
    return cache_root() / "spheres"


def cached_arrays(kind: str, key: str, make: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Arrays built from a mesh, kept in ``cache_root()/kind/key.npz``: read when there, else ``make()`` and
    stored (written beside and renamed; a cache that cannot be written is only not used)."""
    path = cache_root() / kind / f"{key}.npz"
    try:
        with np.load(path, allow_pickle=False) as d:
            return {name: d[name] for name in d.files}
    except (OSError, ValueError):
        pass
    arrays = make()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_npz(path, np.savez, **arrays)
    except OSError as exc:
        log.warning("cannot keep %s in %s: %s", kind, path, exc)
    return arrays


@functools.lru_cache(maxsize=8)
def arm_spheres(description: RobotDescription, prefix: str = "") -> tuple[SphereModel, str]:
    """The arm's sphere model for a description, and where it came from: the bundled UR5's stored spheres when
    its meshes are the bundled ones (a calibrated UR5's are: calibration moves joints, not meshes), else the
    cache (``cache_dir``, by ``geometry_key``), else fitted now (seconds; then stored in the cache)."""
    meshes = collision_meshes(description, PLANNED_LINKS, prefix)
    key = geometry_key(meshes)
    if stored_key(UR5_SPHERES) == key:
        return load_spheres(UR5_SPHERES), f"stored {UR5_SPHERES.name}"
    cached = cache_dir() / f"{key}.npz"
    if stored_key(cached) == key:
        return load_spheres(cached), f"cached {cached}"
    t0 = time.monotonic()
    model, _ = fit_arm(description, PLANNED_LINKS, prefix=prefix)
    took = time.monotonic() - t0
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        save_spheres(cached, model, meshes, description.origin)
        where = f"fitted in {took:.1f} s, cached {cached}"
    except OSError as exc:
        where = f"fitted in {took:.1f} s, not cached ({exc})"
    log.warning("robot spheres for %s %s", description.origin or "the description", where)
    return model, where


def robot_spheres(gripper_boxes: FloatArray, description: RobotDescription | None = None,
                  prefix: str = "") -> SphereModel:
    """The planner's model of the whole robot: the arm's spheres (``arm_spheres``; default the bundled UR5's),
    then the gripper's."""
    arm = arm_spheres(bundled() if description is None else description, prefix)[0]
    grip = gripper_spheres(gripper_boxes, arm.delta)
    return arm if grip is None else arm + grip
