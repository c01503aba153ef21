"""``spacetrees paint`` and ``spacetrees flythrough``: the BSP painter from the command line.

Both build the tree once and print its build time; ``flythrough`` then renders many views along a
camera path (the lecture's flight-simulator case) and prints the per-frame time.
"""

from __future__ import annotations

import time

import numpy as np


def add_commands(sub):
    """Add the ``paint`` and ``flythrough`` subcommands to an argparse subparsers object."""
    from .._cliargs import size_arg

    def common(p):
        p.add_argument("scene", help="mesh file or built-in scene name (e.g. building, cornell)")
        p.add_argument("--size", type=size_arg, default=(512, 512), help="image size WxH (default 512x512)")
        p.add_argument("--order", choices=("back_to_front", "front_to_back"), default="back_to_front",
                       help="painter's order, or front to back with span filling")
        p.add_argument("--heuristic", default="fewest_splits",
                       choices=("first", "random", "fewest_splits", "balanced", "mix"))
        p.add_argument("--candidates", type=int, default=16, help="uniformly drawn split candidates tried per node")
        p.add_argument("--area-candidates", type=int, default=32,
                       help="further candidates drawn with probability proportional to polygon area")
        p.add_argument("--lookahead", type=int, default=48,
                       help="fewest_splits: subsets of at most this many fragments score each candidate by the "
                            "fragments of the greedy subtree it leads to (0: off)")
        p.add_argument("--no-cull", action="store_true", help="draw back faces too")
        p.add_argument("--frustum", action="store_true", help="skip subtrees outside the view frustum")
        p.add_argument("--portals", action="store_true", help="cull through the scene's portals (building)")
        p.add_argument("--fov", type=float, default=None, help="vertical field of view in degrees")

    p = sub.add_parser("paint", help="draw one view of a scene with a BSP tree and no z-buffer (PNG)")
    common(p)
    p.add_argument("-o", "--output", default="paint.png")
    p.add_argument("--ids", default=None, help="also write the triangle-id image as a .npy file")
    p.add_argument("--merge-frustum", action="store_true",
                   help="clip the tree to the view frustum by merging it with the frustum's BSP tree first "
                        "(Naylor et al. 1990), then paint the clipped tree without culling tests")
    p.set_defaults(func=_cmd_paint)

    p = sub.add_parser("flythrough", help="build a BSP tree once and render a camera path (GIF, or MP4 with imageio)")
    common(p)
    p.add_argument("-o", "--output", default="flythrough.gif")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--fps", type=int, default=20)
    p.add_argument("--monsters", type=int, default=0,
                   help="N figures walking through the rooms (a scene with cells: building), drawn after the "
                        "painter with the z-buffer it fills; prints per frame the painter and monster times")
    p.add_argument("--seed", type=int, default=0, help="seed of the monsters' walks")
    p.set_defaults(func=_cmd_flythrough)


def _build(args):
    from .._cliargs import scene_arg
    from ..bsp import BSPTree

    scene = scene_arg(args.scene)
    t0 = time.perf_counter()
    tree = BSPTree(scene, heuristic=args.heuristic, candidates=args.candidates,
                   area_candidates=args.area_candidates, lookahead=args.lookahead, dtype="float64")
    build = time.perf_counter() - t0
    info = tree.info()
    print(f"{args.scene}: {scene.n_triangles} triangles -> {info['fragments']} fragments "
          f"({info['splits']} splits), {info['nodes']} nodes, depth {info['depth']}; build {build:.3f} s")
    return scene, tree


def _paint_kwargs(args, tree):
    if args.portals and getattr(tree.scene, "cells", None) is None:
        raise ValueError(f"scene {args.scene!r} has no cells and portals (use the built-in 'building' scene)")
    return dict(order=args.order, cull=not args.no_cull, frustum=args.frustum, portals=True if args.portals else None)


def _cmd_paint(args):
    from PIL import Image

    from ._path import default_camera
    from ._render import paint

    scene, tree = _build(args)
    cam = default_camera(scene, args.size, args.fov)
    kw = _paint_kwargs(args, tree)
    if getattr(args, "merge_frustum", False):
        from ..bsp import clip_to_frustum

        tree, m = clip_to_frustum(tree, cam)
        print(f"merged with the frustum's tree in {m['seconds'] * 1e3:.1f} ms: nodes visited {m['nodes_visited']}"
              f"/{m['nodes_total']}, kept {m['nodes_kept']}; fragments kept {m['fragments_kept']}"
              f"/{m['fragments_total']} ({m['fragments_clipped']} clipped)")
    first = paint(tree, cam, full=True, **kw)
    t0 = time.perf_counter()
    again = paint(tree, cam, full=True, **kw)
    frame = time.perf_counter() - t0
    s = again.stats
    print(f"paint {args.order}: first frame {first.stats['seconds']:.3f} s (includes compilation), "
          f"next frame {frame * 1e3:.1f} ms; polygons visited {s['polygons_visited']}/{s['polygons_total']}, "
          f"drawn {s['drawn']}, backface culled {s['backface_culled']}, skipped {s['skipped']}; "
          f"nodes visited {s['nodes_visited']}/{s['nodes_total']}"
          + (f"; cells {s['cells_visible']}/{s['cells_total']}" if "cells_visible" in s else ""))
    Image.fromarray(again.image).save(args.output)
    if args.ids:
        np.save(args.ids, again.ids)
    print(f"wrote {args.output}")


def _monster_frames(args, scene):
    """Per frame, the ``dynamic`` list of ``--monsters N`` figures walking through the scene's rooms
    (at half the camera's mean speed), or ``None``."""
    if args.monsters < 0:
        raise ValueError(f"--monsters must be >= 0, got {args.monsters}")
    if not args.monsters:
        return None
    from ._monsters import figure, walk_poses

    path = scene.camera_path
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) if path is not None and len(path) > 1 else 0
    speed = max(0.5 * length / args.frames, 0.02)
    poses = walk_poses(scene, args.monsters, args.frames, speed=speed, seed=args.seed)
    body = figure()
    return [[(body, P) for P in frame] for frame in poses]


def _print_monster_frame(k, s, write):
    write(f"frame {k}: painter {s['painter_seconds'] * 1e3:.1f} ms, monsters {s['monster_seconds'] * 1e3:.1f} ms; "
          f"polygons drawn {s['drawn'] + s['monster_drawn']} ({s['drawn']} static of {s['polygons_total']}, "
          f"{s['monster_drawn']} monster triangles of {s['monster_triangles']}); monsters culled "
          f"{s['monsters_culled']}/{s['monsters']}, monster pixels {s['monster_pixels']}")


def _cmd_flythrough(args):
    from PIL import Image
    from tqdm import tqdm

    from ._path import camera_path
    from ._render import paint

    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    out = str(args.output)
    if not out.lower().endswith((".gif", ".mp4")):
        raise ValueError(f"output must end in .gif or .mp4, got {out!r}")
    scene, tree = _build(args)
    kw = _paint_kwargs(args, tree)
    cams = camera_path(scene, args.frames, args.size, args.fov)
    dynamic = _monster_frames(args, scene)
    frames, times, drawn, mstats = [], [], [], []
    for k, cam in enumerate(tqdm(cams, desc="frames", unit="frame")):
        t0 = time.perf_counter()
        p = paint(tree, cam, full=True, **kw, **({"dynamic": dynamic[k]} if dynamic else {}))
        times.append(time.perf_counter() - t0)
        drawn.append(p.stats["drawn"])
        frames.append(p.image)
        if dynamic:
            _print_monster_frame(k, p.stats, tqdm.write)
            mstats.append((p.stats["painter_seconds"], p.stats["monster_seconds"], p.stats["monster_drawn"]))
    later = times[1:] if len(times) > 1 else times
    print(f"{len(frames)} frames: first {times[0]:.3f} s (includes compilation), then median "
          f"{np.median(later) * 1e3:.1f} ms/frame (max {np.max(later) * 1e3:.1f} ms); "
          f"mean polygons drawn {np.mean(drawn):.0f}/{tree.n_fragments}")
    if len(mstats) > 1:
        m = np.array(mstats[1:])
        print(f"{args.monsters} monsters: median painter {np.median(m[:, 0]) * 1e3:.1f} ms/frame (z-fill included), "
              f"monsters {np.median(m[:, 1]) * 1e3:.1f} ms/frame; mean monster triangles drawn {m[:, 2].mean():.0f}")
    if out.lower().endswith(".gif"):
        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=int(1000 / max(args.fps, 1)), loop=0)
    else:
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise ValueError("writing MP4 needs imageio with an ffmpeg plugin (pip install imageio[ffmpeg]); "
                             "write a .gif instead") from None
        imageio.mimwrite(out, frames, fps=args.fps)
    print(f"wrote {out}")
