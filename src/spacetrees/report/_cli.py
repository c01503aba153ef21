"""``spacetrees report -o report.html``: the self-contained report page (see :mod:`spacetrees.report`)."""

from __future__ import annotations


def _cmd_report(args):
    from .._cliargs import scene_arg
    from . import write_report

    scene = scene_arg(args.mesh)
    structures = args.structures.split(",") if args.structures else None
    out = write_report(scene, args.output, structures, args.size, title=f"spacetrees report: {args.mesh}",
                       bench=args.bench, repeats=args.repeats, threads=args.threads, planar=args.planar)
    print(f"wrote {args.output}: {len(out['rows'])} structures, {out['images']} images"
          + (f" (not built: {', '.join(out['skipped'])})" if out["skipped"] else ""))
    for r in out["rows"]:
        print(f"  {r['structure']:12s} build {r['build_s']:7.3f} s  {r['mrays_s']:7.2f} Mrays/s  "
              f"{r['nodes']:8.1f} nodes  {r['tests']:9.1f} tests per ray")


def add_commands(subparsers):
    from .._cliargs import size_arg

    p = subparsers.add_parser("report", help="write one self-contained HTML page: table, plots, pictures, heat maps")
    p.add_argument("mesh", nargs="?", default="stadium", help="mesh file or built-in scene (default: stadium)")
    p.add_argument("-o", "--output", default="report.html")
    p.add_argument("--structures", default=None, help="comma-separated structures (default: all but brute)")
    p.add_argument("--size", type=size_arg, default=(320, 240), help="picture and camera-ray size WxH (default 320x240)")
    p.add_argument("--bench", default=None, help="a 'spacetrees bench' results folder or bench.json to include")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--no-planar", dest="planar", action="store_false", help="leave out the 2-D teaching pictures")
    p.set_defaults(func=_cmd_report)
