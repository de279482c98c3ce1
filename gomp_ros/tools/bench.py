"""``make bench``: plan every scene of the suite through the worker pool and print a table per scene.

Per scene: candidates, successes of those planned, those branch and bound left unplanned (``pruned``: no
motion of theirs could beat one the waves before had) and those whose search it stopped short
(``settled``), per-candidate planning time of those planned (median, p90; one core each), the whole
request's wall time (median of ``--repeat`` requests of the scene on the same pool, as a running node sees
them; the other columns are the first request's), motion time of the successes (mean) and of the chosen
one, and the median ratios to the motion time of: the paper's lift/move/lower baseline (the grasp and the
place pose as given, no rotation) at UR default speed and at the robot's limits, the same at the limits
from the motion's own end configurations (``x own ends``), and the motion over the bang-bang bound of its
own end points. Every success is also checked against the scene's ground truth (``truth ok``).
Then each candidate is sent alone, as a request of its own on the same pool (what an orchestrator that
sends only its best grasp waits for): that request's wall time from the call to the answer (``1-cand``
median and p90; its image mapped already, as the node maps the latest image while it waits for a
request), how many are planned alone (``alone ok``), the fastest motion any candidate reaches alone
(``alone best``) and
how much slower the whole request's chosen motion is (``gap``; the ALL row: the largest).

Then the cells by class (``bench_cells``), the development split and, apart, the held-out split: how many
of the grasps the robot can take (by the exact ground truth) are planned alone and in their scene's request,
invalid trajectories, the one-grasp request's time, and whether the camera frame and the base frame agree.
Then a request's time by its size (``bench_sizes``): each class of both splits with 28 and 112 candidates.
Then the whole pick on the same splits (``bench_pick``): approach + transport from start states above and
beside the bin, against planning the two apart and the paper's baseline cycle at UR default speed.
Then the other arms (``bench_arms``): the UR3, the UR10 and a calibrated UR5 from their descriptions on the
cells of both splits sized for each reach, against the UR5, and how fast each description is ready at start.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import platform
import statistics
import sys
import time

import numpy as np

from gomp_ros.core.geometry import pose_to_matrix
from gomp_ros.core.heightmap import MapCache
from gomp_ros.core.results import Status
from gomp_ros.core.robot import RobotModel
from gomp_ros.parallel.pool import PlannerPool
from gomp_ros.parallel.request import PlanRequest, plan
from gomp_ros.scenegen import generate, render_scene_depth, scene_config, scene_suite
from gomp_ros.scenegen.verify import verify
from gomp_ros.tools.bench_arms import COLUMNS as ARM_COLUMNS
from gomp_ros.tools.bench_arms import START_COLUMNS
from gomp_ros.tools.bench_arms import run as run_arms
from gomp_ros.tools.bench_cells import COLUMNS as CELL_COLUMNS
from gomp_ros.tools.bench_cells import run_split
from gomp_ros.tools.bench_pick import COLUMNS as PICK_COLUMNS
from gomp_ros.tools.bench_pick import run_split as run_pick_split
from gomp_ros.tools.bench_sizes import SIZES, run_sizes
from gomp_ros.tools.bench_sizes import columns as size_columns

COLUMNS = ("scene", "cands", "ok", "pruned", "settled", "t/cand med", "t/cand p90", "scene t", "motion mean", "chosen",
           "x UR default", "x limits", "x own ends", "/ bound", "truth ok", "1-cand med", "1-cand p90",
           "alone ok", "alone best", "gap")


def run_scene(spec, seed: int, budget: float | None, solver: str | None, workers: int | None,
              repeat: int = 1, single: bool = True) -> dict:
    truth = generate(spec, seed)
    depth = render_scene_depth(truth, spec)
    cfg = scene_config(spec, truth)
    if solver:
        cfg = dataclasses.replace(cfg, qp_solver=solver)
    if budget:
        cfg = dataclasses.replace(cfg, time_budget=budget)
    req = PlanRequest(depth, np.array(truth.intrinsics.k).reshape(3, 3), truth.camera_matrix(),
                      list(truth.candidate_matrices()), pose_to_matrix(cfg.place_pose))
    walls, outs = [], []
    maps = MapCache()
    with PlannerPool(cfg, size=workers) as pool:
        for _ in range(max(1, repeat)):
            t0 = time.perf_counter()
            outs.append(plan(pool, req, cfg, maps=maps))
            walls.append(time.perf_counter() - t0)
        # each candidate as a request of its own (an orchestrator that sends only its best grasp): the
        # request's latency, and the fastest motion any candidate has alone
        alone, latencies = [], []
        if single:
            for g in req.grasps:
                one = dataclasses.replace(req, grasps=[g])
                t0 = time.perf_counter()
                res = plan(pool, one, cfg, maps=maps)
                latencies.append(time.perf_counter() - t0)
                if res.best is not None:
                    alone.append(res.best.duration)
    out, wall = outs[0], statistics.median(walls)
    pruned = [c for c in out.candidates if c.status == Status.PRUNED]
    model = RobotModel(joint_names=cfg.joint_names, tcp_offset=cfg.tcp_offset)
    ok = [c for c in out.candidates if c.ok]
    truth_ok = sum(
        verify(truth, c.index, c.trajectory.q, c.trajectory.v, cfg.t_step, model, cfg.v_max, cfg.a_max,
               cfg.grasp_rotation_limit, cfg.place_rotation_limit, cfg.gripper_half_width, cfg.finger_length,
               cfg.gripper_boxes).ok
        for c in ok)
    times = [c.planning_time for c in out.candidates if c.status != Status.PRUNED]
    gap = out.best.duration - min(alone) if out.best and alone else None
    return {
        "scene": spec.name, **figures(times, ok), "cands": str(len(out.candidates)), "pruned": str(len(pruned)),
        "scene t": f"{wall:.2f}",
        "chosen": f"{out.best.duration:.3f}" if out.best else "-", "truth ok": f"{truth_ok}/{len(ok)}",
        **latency_figures(latencies), "alone best": f"{min(alone):.3f}" if alone else "-",
        "alone ok": f"{len(alone)}/{len(latencies)}" if single else "-",
        "gap": f"{1000 * gap:+.0f} ms" if gap is not None else "-",
        "_times": times, "_ok": ok, "_latencies": latencies, "_gap": gap, "_pruned": len(pruned),
        "_alone_ok": len(alone),
    }


def latency_figures(latencies: list[float]) -> dict[str, str]:
    """One-candidate requests' wall time, median and p90 (ms)."""
    if not latencies:
        return {"1-cand med": "-", "1-cand p90": "-"}
    return {"1-cand med": f"{1000 * statistics.median(latencies):.0f} ms",
            "1-cand p90": f"{1000 * np.percentile(latencies, 90):.0f} ms"}


def figures(times: list[float], ok: list) -> dict[str, str]:
    """The columns over the planned candidates: successes, planning times, motion times and the medians of
    the ratios (the candidate count is the caller's: pruned ones count there)."""

    def med(xs: list[float]) -> float:
        return statistics.median(xs) if xs else float("nan")

    return {
        "ok": f"{len(ok)}/{len(times)}",  # (of those planned: not pruned)
        "settled": str(sum(bool(c.stats.get("settled")) for c in ok)),
        "t/cand med": f"{med(times):.3f}", "t/cand p90": f"{np.percentile(times, 90):.3f}",
        "motion mean": f"{statistics.fmean([c.duration for c in ok]):.3f}" if ok else "-",
        "x UR default": f"{med([c.baseline_duration / c.duration for c in ok]):.2f}",
        "x limits": f"{med([c.baseline_limits_duration / c.duration for c in ok]):.2f}",
        "x own ends": f"{med([c.baseline_own_ends_duration / c.duration for c in ok]):.2f}",
        "/ bound": f"{med([c.duration / c.lower_bound for c in ok]):.3f}",
    }


def table(rows: list[dict], columns: tuple[str, ...] = COLUMNS) -> str:
    widths = [max(len(c), *(len(str(r[c])) for r in rows)) for c in columns]
    line = "| " + " | ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(str(r[c]).ljust(w) for c, w in zip(columns, widths, strict=True)) + " |"
            for r in rows]
    return "\n".join([line, sep, *body])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gomp_bench", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1, help="scenes per suite spec")
    ap.add_argument("--budget", type=float, default=None, help="time budget per request (s); default: params")
    ap.add_argument("--solver", default=None, help="QP solver (osqp or piqp); default: params")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--only", default=None, help="run only the suite specs whose name contains this")
    ap.add_argument("--repeat", type=int, default=3,
                    help="requests per scene on the same pool; 'scene t' is their median wall time")
    ap.add_argument("--no-single", action="store_true",
                    help="skip the one-candidate requests (the 1-cand, alone best and gap columns)")
    ap.add_argument("--split", choices=("all", "suite", "dev", "heldout", "sizes", "pick", "arms"), default="all",
                    help="the suite's table, the cells by class of the development or the held-out split, a "
                         "request's time by its size on both splits, the whole pick on both splits, the other arms "
                         "on both splits, or all")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)),
                    help="candidates per request of the sizes table (comma-separated)")
    ap.add_argument("--pick-seeds", type=int, default=1, help="scenes per class for the whole pick's table")
    ap.add_argument("--cell-seeds", type=int, default=2, help="scenes per class of the dev and held-out splits")
    args = ap.parse_args(argv)
    print(f"gomp_ros benchmark, {datetime.date.today()}, {platform.machine()} {platform.processor() or ''}, "
          f"python {platform.python_version()}")
    if args.split in ("all", "suite"):
        suite_table(args)
    for split in ("dev", "heldout"):
        if args.split in ("all", split):
            rows, refused = run_split(split, args.cell_seeds, args.workers, args.only)
            what = "seeds and classes nothing else uses" if split == "heldout" else "the seeds tests and tuning use"
            print(f"\ncells by class, {split} split ({what}):")
            print(table(rows, CELL_COLUMNS))
            for line in refused:
                print(f"  {line}")
    if args.split in ("all", "sizes"):
        sizes = tuple(int(x) for x in args.sizes.split(","))
        rows = [r for split in ("dev", "heldout")
                for r in run_sizes(split, sizes, args.repeat, args.workers, args.only)]
        print(f"\na request's wall time by its candidates (median of {args.repeat} after a warm-up, s) and its answer, "
              "each class's first scene, both splits:")
        print(table(rows, size_columns(sizes)))
    if args.split in ("all", "pick"):
        rows, notes = [], []
        for split in ("dev", "heldout"):
            r, n = run_pick_split(split, args.pick_seeds, args.workers, args.only)
            rows += r
            notes += [f"{split}: {x}" for x in n]
        print("\nthe whole pick (approach + transport motion time, s), both splits, from two start states:")
        print(table(rows, PICK_COLUMNS))
        for line in notes:
            print(f"  {line}")
    if args.split in ("all", "arms"):
        rows, starts, notes = run_arms(args.workers, args.only)
        print("\nany UR arm from its description, the cells of both splits sized for its reach (one per class):")
        print(table(rows, ARM_COLUMNS))
        for line in notes:
            print(f"  {line}")
        print("\nstart-up: a description made ready in a fresh process, first (spheres fitted) and second (cached):")
        print(table(starts, START_COLUMNS))
    return 0


def suite_table(args: argparse.Namespace) -> None:
    """The scene suite's table (``scene_suite``)."""
    rows = []
    for spec in scene_suite():
        if args.only and args.only not in spec.name:
            continue
        for k in range(args.seeds):
            row = run_scene(spec, spec.seed + 100 * k, args.budget, args.solver, args.workers, args.repeat,
                            not args.no_single)
            rows.append(row)
            print(f"{row['scene']}: {row['ok']} planned, scene {row['scene t']} s", file=sys.stderr, flush=True)
    all_times = [t for r in rows for t in r["_times"]]
    all_ok = [c for r in rows for c in r["_ok"]]
    gaps = [r["_gap"] for r in rows if r["_gap"] is not None]
    n_alone = sum(len(r["_latencies"]) for r in rows)
    total = {"scene": "ALL", **figures(all_times, all_ok), "cands": str(sum(int(r["cands"]) for r in rows)),
             "pruned": str(sum(r["_pruned"] for r in rows)),
             "scene t": "", "chosen": "", "truth ok": "",
             **latency_figures([t for r in rows for t in r["_latencies"]]), "alone best": "",
             "alone ok": f"{sum(r['_alone_ok'] for r in rows)}/{n_alone}" if n_alone else "-",
             "gap": f"max {1000 * max(gaps):+.0f} ms" if gaps else "-"}
    print(table([*rows, total]))


if __name__ == "__main__":
    sys.exit(main())
