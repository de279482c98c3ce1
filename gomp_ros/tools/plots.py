"""Plots of a plan (matplotlib, no display needed): the paper's Fig. 4 and a top view of the scene."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gomp_ros.core.heightmap import HeightMap  # noqa: E402
from gomp_ros.core.results import Status, Trajectory  # noqa: E402

STATUS_COLOURS = {Status.SUCCESS: "tab:green", Status.TIMED_OUT: "tab:orange", Status.PRUNED: "tab:gray"}


def plot_horizons(history: Sequence[Trajectory], v_max: np.ndarray, a_max: np.ndarray, path: Path,
                  title: str = "") -> Path:
    """Joint velocities (top) and accelerations (bottom) of successively shorter feasible trajectories,
    left to right (at most four columns: the first, two in between, the last), with the limits dashed."""
    picks = list(history)
    if len(picks) > 4:
        idx = np.unique(np.linspace(0, len(picks) - 1, 4).round().astype(int))
        picks = [picks[i] for i in idx]
    fig, axes = plt.subplots(2, len(picks), figsize=(3.6 * len(picks), 5.2), sharey="row", squeeze=False)
    for col, traj in enumerate(picks):
        t = traj.times
        acc = traj.accelerations
        ax_v, ax_a = axes[0, col], axes[1, col]
        for j in range(traj.q.shape[1]):
            ax_v.plot(t, traj.v[:, j], lw=1.2, label=f"joint {j + 1}")
            ax_a.step(t[:-1], acc[:, j], where="post", lw=1.0)
        for ax, lim in ((ax_v, v_max), (ax_a, a_max)):
            for value in np.unique(np.round(lim, 9)):
                ax.axhline(value, ls="--", c="k", lw=0.7)
                ax.axhline(-value, ls="--", c="k", lw=0.7)
        label = "final" if col == len(picks) - 1 else ("initial" if col == 0 else "")
        ax_v.set_title(f"{label} H = {traj.horizon} ({traj.duration:.3f} s)".strip())
        ax_a.set_xlabel("time (s)")
    axes[0, 0].set_ylabel("joint velocity (rad/s)")
    axes[1, 0].set_ylabel("joint acceleration (rad/s²)")
    axes[0, -1].legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_top_view(hmap: HeightMap, grasps: Sequence[np.ndarray | None], statuses: Sequence[Status], chosen: int,
                  tcp_path: np.ndarray | None, boxes: np.ndarray, path: Path, title: str = "",
                  arm: tuple[np.ndarray, np.ndarray] | None = None) -> Path:
    """The height map from above (colour = height), every candidate (a dot with its grasp axis, coloured by
    status), the chosen one ringed, the chosen trajectory's TCP path, the static boxes' outlines and, when
    given, the arm's footprint at the pick: arm = (centres (B, 3) m, radii (B,) m) of the robot's spheres
    there."""
    ny, nx = hmap.shape
    x0, y0 = hmap.origin - hmap.cell / 2
    extent = (x0, x0 + nx * hmap.cell, y0, y0 + ny * hmap.cell)
    fig, ax = plt.subplots(figsize=(8, 7))
    im = ax.imshow(hmap.z, origin="lower", extent=extent, cmap="viridis")
    fig.colorbar(im, ax=ax, label="height (m)", shrink=0.8)
    for g, st in zip(grasps, statuses, strict=True):
        if g is None:
            continue
        c = STATUS_COLOURS.get(st, "tab:red")
        p, x = g[:3, 3], g[:3, 0] * 0.03
        ax.plot([p[0] - x[0], p[0] + x[0]], [p[1] - x[1], p[1] + x[1]], c=c, lw=2)
        ax.plot(p[0], p[1], "o", c=c, ms=4)
    if 0 <= chosen < len(grasps) and grasps[chosen] is not None:
        p = grasps[chosen][:3, 3]
        ax.plot(p[0], p[1], "o", mfc="none", mec="tab:orange", ms=14, mew=2, label=f"chosen: candidate {chosen}")
    if tcp_path is not None:
        ax.plot(tcp_path[:, 0], tcp_path[:, 1], "-", c="tab:orange", lw=2, label="TCP path")
        ax.plot(tcp_path[-1, 0], tcp_path[-1, 1], "s", c="tab:orange", ms=7, label="place")
    if arm is not None:
        for k, (c, r) in enumerate(zip(*arm, strict=True)):
            ax.add_patch(plt.Circle((c[0], c[1]), r, fc=(0.85, 0.85, 0.9, 0.25), ec=(0.9, 0.9, 0.95, 0.8), lw=0.8,
                                    label="the robot at the pick (its spheres)" if k == 0 else None))
    for b in np.asarray(boxes).reshape(-1, 6):
        (cx, cy), (sx, sy) = b[:2], b[3:5]
        ax.add_patch(plt.Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, fill=False, ec="tab:red", lw=1))
    ax.set_xlabel("x (m, base_link)")
    ax.set_ylabel("y (m, base_link)")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.legend(loc="lower right", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
