"""``spacetrees show``: a picture of a structure over a mesh (or the 2-D teaching scene), or a heat map
of the per-pixel work of its closest-hit query."""

from __future__ import annotations

import time

#: Names of the 2-D teaching scene on the command line.
PLANAR_NAMES = ("planar", "2d")


def show_to_file(mesh, path, structure=None, size=(640, 480), heatmap=None, max_level=None):
    """Draw ``structure`` (or its heat map ``"nodes"``/``"tests"``) for ``mesh`` into the PNG ``path``.

    ``mesh`` is a mesh path, a built-in scene name, or ``"planar"`` for the 2-D teaching scene (its
    structures: ``quadtree``, ``kdtree``, ``bsp``; its heat map: quadtree cells per nearest-point
    query). Returns a dict describing what was drawn.
    """
    from . import heatmap_picture, save_png, structure_picture

    if str(mesh) in PLANAR_NAMES:
        from ..planar import STRUCTURES, heatmap as planar_heatmap, picture, teaching_scene

        structure = structure or "quadtree"
        if structure not in STRUCTURES:
            raise ValueError(f"structure for the 2-D scene must be one of {', '.join(STRUCTURES)}, got {structure!r}")
        pts, segs = teaching_scene()
        if heatmap:
            image, _ = planar_heatmap(pts, size)
        else:
            image = picture(pts, segs, structure, size)
        save_png(image, path)
        return {"scene": "planar", "structure": structure, "size": size, "heatmap": heatmap}
    from .._cliargs import scene_arg
    from ..accel import build
    from ..camera import Camera

    structure = structure or "bvh"
    if heatmap not in (None, "nodes", "tests"):
        raise ValueError(f"heatmap must be 'nodes' or 'tests', got {heatmap!r}")
    scene = scene_arg(str(mesh))
    t0 = time.perf_counter()
    accel = build(scene, structure)
    cam = Camera.default_for(scene, *size)
    if heatmap:
        image, values = heatmap_picture(accel, cam, heatmap)
        extra = {"mean": float(values.mean()), "max": int(values.max())}
    else:
        image = structure_picture(accel, cam, max_level)
        extra = {}
    save_png(image, path)
    return {"scene": str(mesh), "structure": structure, "size": size, "heatmap": heatmap,
            "seconds": time.perf_counter() - t0, **extra}


def _cmd_show(args):
    info = show_to_file(args.mesh, args.output, args.structure, args.size, args.heatmap, args.max_level)
    what = f"{info['heatmap']} heat map" if info["heatmap"] else "structure"
    more = f" (mean {info['mean']:.1f}, max {info['max']} per ray)" if "mean" in info else ""
    print(f"wrote {args.output}: {info['structure']} {what} of {info['scene']}, {args.size[0]}x{args.size[1]}{more}")


def add_commands(subparsers):
    from .._cliargs import size_arg

    p = subparsers.add_parser("show", help="draw a structure over a mesh (or the 2-D scene 'planar'), or a work heat map")
    p.add_argument("mesh", help="mesh file, built-in scene name, or 'planar' for the 2-D teaching scene")
    p.add_argument("--structure", default=None,
                   help="structure to draw (default bvh; for 'planar': quadtree, kdtree or bsp)")
    p.add_argument("--heatmap", choices=("nodes", "tests"), default=None,
                   help="draw the per-pixel work counter of the closest-hit query instead")
    p.add_argument("--max-level", type=int, default=None, help="deepest tree level drawn")
    p.add_argument("-o", "--output", default="show.png")
    p.add_argument("--size", type=size_arg, default=(640, 480), help="image size WxH (default 640x480)")
    p.set_defaults(func=_cmd_show)
