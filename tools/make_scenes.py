#!/usr/bin/env python3
"""Write synthetic bin-picking scenes (bag + params.yaml + scene.json) for tests, demos and benchmarks.

Usage (from the repository root)::

    python tools/make_scenes.py OUT_DIR [--n N] [--seed S] [--storage mcap|sqlite3] [--force]

Scene ``i`` (0-based) uses spec ``i % len(scene_suite())`` of :func:`gomp_ros.scenegen.scene_suite` with
seed ``S + i`` and goes to ``OUT_DIR/NNN_<spec name>/`` (``NNN`` = ``i`` with three digits), written by
:func:`gomp_ros.scenegen.write_scene`. An existing scene directory is refused (nothing is written) unless
``--force``, which replaces it. One line is printed per scene; errors are one line on stderr, exit status 1.
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import sys
from pathlib import Path
from types import ModuleType

_REPO_ROOT = Path(__file__).resolve().parents[1]


def _scenegen() -> ModuleType:
    """``gomp_ros.scenegen``; from this checkout when ``gomp_ros`` is not installed."""
    try:
        return importlib.import_module("gomp_ros.scenegen")
    except ModuleNotFoundError as exc:
        if exc.name not in ("gomp_ros", "gomp_ros.scenegen"):
            raise
    sys.path.insert(0, str(_REPO_ROOT))
    return importlib.import_module("gomp_ros.scenegen")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _parser(n_specs: int) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="make_scenes.py",
        description="Write synthetic bin-picking scenes: OUT_DIR/NNN_<name>/{bag,params.yaml,scene.json}.",
    )
    parser.add_argument("out_dir", type=Path, metavar="OUT_DIR", help="where the scene directories go")
    parser.add_argument(
        "--n", type=_positive_int, default=n_specs, help=f"number of scenes (default {n_specs}: the whole suite)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of scene 0; scene i uses seed + i (default 0)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    parser.add_argument("--force", action="store_true", help="replace scene directories that exist already")
    return parser


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def main(argv: list[str] | None = None) -> int:
    sg = _scenegen()
    from gomp_ros.bags.bagio import BagError

    suite = sg.scene_suite()
    args = _parser(len(suite)).parse_args(argv)
    out_dir: Path = args.out_dir
    plan = [(i, suite[i % len(suite)], args.seed + i) for i in range(args.n)]
    dirs = [out_dir / f"{i:03d}_{spec.name}" for i, spec, _ in plan]

    if not args.force:
        existing = [d for d in dirs if d.exists() or d.is_symlink()]
        if existing:
            more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
            print(f"make_scenes: error: {existing[0]} exists already{more}; use --force to replace", file=sys.stderr)
            return 1

    for (i, spec, seed), scene_dir in zip(plan, dirs, strict=True):
        try:
            truth = sg.generate(spec, seed)
            if scene_dir.exists() or scene_dir.is_symlink():
                _remove(scene_dir)
            sg.write_scene(truth, spec, scene_dir, storage=args.storage)
        except (sg.SceneError, BagError, OSError, ValueError) as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            print(f"make_scenes: error: scene {i} ({spec.name}, seed {seed}): {reason}", file=sys.stderr)
            return 1
        print(
            f"{scene_dir}: {spec.name} seed {seed}, {len(truth.objects)} objects, "
            f"{len(truth.candidates)} candidates in {len(truth.requests)} request(s), "
            f"{spec.depth_encoding} depth, grasps in {spec.grasp_frame}, {args.storage}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
