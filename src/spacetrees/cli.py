"""The ``spacetrees`` command line: ``demo``, ``render``, ``info``, ``bench`` and the subcommands that
other modules add (each module with an ``add_commands(subparsers)`` function listed in ``_PLUGINS``)."""

from __future__ import annotations

import argparse
import importlib
import sys

from ._cliargs import scene_arg as _scene_arg, size_arg as _size

_PLUGINS = ("spacetrees.bench", "spacetrees.painter._cli", "spacetrees.neighbors._cli", "spacetrees.instances._cli",
            "spacetrees.show._cli", "spacetrees.report._cli")


def build_parser():
    parser = argparse.ArgumentParser(prog="spacetrees", description="Spatial data structures for ray tracing.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="build every structure on the stadium scene, render demo.png, print a table")
    p.add_argument("--scene", default="stadium", help="built-in scene name (default: stadium)")
    p.add_argument("-o", "--output", default="demo.png")
    p.add_argument("--size", type=_size, default=(512, 384), help="image size WxH (default 512x384)")
    p.add_argument("--structures", default=None, help="comma-separated structures (default: all)")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--no-warm-up", dest="warm_up", action="store_false",
                   help="do not compile the kernels in a second process ahead of use (first runs only)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("render", help="ray trace a mesh file (or built-in scene) with shadows")
    p.add_argument("mesh", help="mesh file (OBJ, PLY, STL, OFF, glTF...) or built-in scene name")
    p.add_argument("-o", "--output", default="render.png")
    p.add_argument("--structure", default="bvh")
    p.add_argument("--size", type=_size, default=(512, 512))
    p.add_argument("--bounces", type=int, default=1, help="mirror bounces of the recursive tracer")
    p.add_argument("--threads", type=int, default=None)
    from .whitted._cli import add_render_arguments

    add_render_arguments(p)

    p.add_argument("--dask", metavar="SCHEDULER|local", default=None,
                   help="render in tiles on a Dask cluster: a scheduler address, or 'local' for a LocalCluster "
                        "(one worker process per core, one thread each); needs the dask extra")
    p.add_argument("--tile-rows", type=int, default=256, help="image rows per Dask tile (default 256)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("info", help="describe a mesh and the structures built over it")
    p.add_argument("mesh")
    p.add_argument("--structure", default="bvh")
    p.add_argument("--distance-field", action="store_true",
                   help="also draw the signed distance on a slice through the mesh (colour map, zero contour)")
    p.add_argument("-o", "--output", default="slice.png", help="picture of --distance-field (default slice.png)")
    p.add_argument("--axis", choices=("x", "y", "z"), default="z", help="the slice's normal axis (default z)")
    p.add_argument("--at", type=float, default=None, help="the slice's coordinate (default: middle of the bounds)")
    p.add_argument("--size", type=_size, default=(512, 512), help="samples WxH of the slice (default 512x512)")
    p.set_defaults(func=_cmd_info)

    for name in _PLUGINS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue
            raise
        module.add_commands(sub)
    return parser


def _cmd_demo(args):
    from .render import run_demo

    structures = args.structures.split(",") if args.structures else None
    run_demo(args.scene, args.output, args.size, structures, args.threads, warm_up=args.warm_up)


def _cmd_render(args):
    if args.mesh == "whitted" or args.whitted:
        from .whitted._cli import run_render

        return run_render(args)
    from .render import render_to_file

    scene = _scene_arg(args.mesh)
    render_to_file(scene, args.output, args.structure, args.size, args.bounces, args.threads, args.dask, args.tile_rows)


def _cmd_info(args):
    import json

    from .accel import build

    scene = _scene_arg(args.mesh)
    lo, hi = scene.bounds
    print(f"{args.mesh}: {len(scene.vertices)} vertices, {scene.n_triangles} triangles, "
          f"{len(scene.names)} geometries; bounds {lo.round(4).tolist()} .. {hi.round(4).tolist()}")
    accel = build(scene, args.structure)
    print(json.dumps(accel.info(), indent=2, default=str))
    if getattr(args, "distance_field", False):
        from ._field import distance_field_png

        field = distance_field_png(accel, args.output, args.axis, args.size, args.at)
        print(f"wrote {args.output}: signed distance {field.min():.4g} .. {field.max():.4g} on {args.size[0]}x{args.size[1]} samples")


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"spacetrees {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
