"""``spacetrees bench`` on the command line: its options, their configuration, and the command itself."""

from __future__ import annotations

import argparse
import warnings

from .._cliargs import size_arg
from .peers import PEERS
from .report import format_report, write
from .runner import make_config, run
from .scaling import add_scaling_arguments
from .scenes import DEFAULT_SCENES, QUICK_SCENES, default_meshes_dir

#: The command's one-line description (``spacetrees bench --help``).
DESCRIPTION = ("``spacetrees bench``: build time, memory and ray throughput of every structure against Embree "
               "and Open3D.")


def _parse_limits(text):
    """``"bsp=300000,octree=2e6"`` -> ``{"bsp": 300000, "octree": 2000000}``."""
    limits = {}
    for item in filter(None, (text or "").split(",")):
        if "=" not in item:
            raise ValueError(f"--max-triangles entries must look like structure=N, got {item!r}")
        key, value = item.split("=", 1)
        limits[key.strip()] = int(float(value))
    return limits


def add_arguments(p):
    """Add the options of ``spacetrees bench`` to the ``argparse`` parser ``p``."""
    p.add_argument("--scenes", default=None,
                   help="comma-separated scenes: built-in names with optional :key=value parameters "
                        "(sphere:triangles=20000), 'meshes' (every mesh in --meshes), a mesh stem or file "
                        f"(default: {','.join(DEFAULT_SCENES)})")
    p.add_argument("--structures", default=None, help="comma-separated structures (default: all but brute)")
    p.add_argument("--peers", default=",".join(PEERS),
                   help=f"comma-separated peers, or 'none' (default: {','.join(PEERS)})")
    p.add_argument("--threads", type=int, default=2, help="threads for everyone (default 2)")
    p.add_argument("--repeats", type=int, default=None, help="timed runs per measurement, median taken (default 3)")
    p.add_argument("--camera", type=size_arg, default=None, help="coherent rays: camera size WxH (default 1024x1024)")
    p.add_argument("--random-rays", type=int, default=None, help="incoherent rays (default 1000000)")
    p.add_argument("--stats-rays", type=int, default=None, help="rays of the counter (stats) runs (default 65536)")
    p.add_argument("--no-shadows", action="store_true", help="leave out the shadow-ray (occluded) set")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--meshes", default=None, help="folder of real meshes (default: ../shared/meshes of the project)")
    p.add_argument("--out", default="bench-results", help="output folder for bench.json and bench.png")
    p.add_argument("--max-build-seconds", type=float, default=120.0,
                   help="a structure whose build takes longer is skipped on scenes at least as large")
    p.add_argument("--max-query-seconds", type=float, default=None,
                   help="time budget per structure and ray set: when a full run (estimated from a warm-up subset) "
                        "would take over a quarter of it, time an evenly strided subset that fits (default 60, --quick 5)")
    p.add_argument("--max-triangles", default="", help="per-structure size limits, e.g. bsp=300000,octree=2000000")
    p.add_argument("--no-embree-processes", action="store_true",
                   help="measure Embree in one thread only (no multi-process figure)")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--neighbors", action="store_true",
                   help="benchmark the k-nearest-point query instead (spacetrees.neighbors against scipy, pykdtree, Open3D)")
    p.add_argument("--quick", action="store_true",
                   help="smoke configuration: 256x256 camera, 65536 random rays, small scenes, 1 repeat")
    add_scaling_arguments(p)


def config_from_args(args):
    """The configuration (:func:`~spacetrees.bench.make_config`) of parsed ``spacetrees bench`` options."""
    quick = args.quick
    peers = [] if args.peers.strip().lower() in ("", "none") else [p.strip() for p in args.peers.split(",") if p.strip()]
    return make_config(
        scenes=args.scenes.split(",") if args.scenes else list(QUICK_SCENES if quick else DEFAULT_SCENES),
        structures=args.structures.split(",") if args.structures else None,
        peers=peers, threads=args.threads,
        repeats=args.repeats if args.repeats is not None else (1 if quick else 3),
        camera=args.camera or ((256, 256) if quick else (1024, 1024)),
        random_rays=args.random_rays if args.random_rays is not None else (65536 if quick else 1_000_000),
        stats_rays=args.stats_rays if args.stats_rays is not None else (16384 if quick else 65536),
        shadows=not args.no_shadows, seed=args.seed, meshes=args.meshes or default_meshes_dir(), out=args.out,
        max_build_seconds=args.max_build_seconds,
        max_query_seconds=args.max_query_seconds if args.max_query_seconds is not None else (5.0 if quick else 60.0),
        max_triangles=_parse_limits(args.max_triangles), embree_processes=not args.no_embree_processes,
        plot=not args.no_plot, progress=not args.no_progress, quick=quick,
    )


def _cmd_bench(args):
    if args.threads < 1:
        raise ValueError("--threads must be >= 1")
    if getattr(args, "neighbors", False):
        from .neighbors import main_from_args

        return main_from_args(args)
    if getattr(args, "scaling", False):
        from .scaling import main_from_args as scaling_main

        return scaling_main(args)
    for name in ("repeats", "random_rays", "stats_rays"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    config = config_from_args(args)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*TBB.*")  # numba falls back to another threading layer
        results = run(config)
    paths = write(results, config["out"], config["plot"])
    print(format_report(results))
    print("\nwrote " + ", ".join(map(str, paths)))
    return 0


def add_commands(subparsers):
    """Add ``bench`` to the ``spacetrees`` command line (``subparsers`` of ``argparse``)."""
    p = subparsers.add_parser("bench", help="benchmark every structure against Embree and Open3D",
                              description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=_cmd_bench)


def main(argv=None):
    """``spacetrees bench`` as a function: ``main(["--quick", "--out", "results"])``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="spacetrees bench")
    add_arguments(parser)
    args = parser.parse_args(argv)
    return _cmd_bench(args)
