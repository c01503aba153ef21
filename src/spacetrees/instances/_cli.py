"""``spacetrees animate``: the teapot moving through the stadium, refit against rebuild against instances.

Each frame places the teapot (the dense object of :func:`spacetrees.demo.stadium`) at the next pose
of its path and keeps three structures up to date with it:

* a BVH over the whole scene, refitted to the moved vertices (:meth:`~spacetrees.Accelerator.refit`,
  ``rebuild=False``), with its SAH cost against the cost at build time (the ``"auto"`` rule rebuilds
  above :data:`~spacetrees.accel.REBUILD_RATIO`);
* the same BVH built from scratch on the moved scene;
* :class:`~spacetrees.instances.Instances` of the stadium and the teapot, where only the teapot's
  transform changes (:meth:`~spacetrees.instances.Instances.set_transform`: the top level only).

It prints the three times per frame, renders the instances (shadows, the field's reflection) into a
GIF with Pillow, and checks that the refitted BVH sees the same camera hits as the instances.
"""

from __future__ import annotations

import time

import numpy as np

from .._cliargs import size_arg


def add_commands(sub):
    """Add the ``animate`` subcommand to an argparse subparsers object."""
    p = sub.add_parser("animate", help="move the teapot through the stadium: refit vs rebuild vs instances, GIF")
    p.add_argument("-o", "--output", default="animate.gif", help="GIF file (default animate.gif)")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--size", type=size_arg, default=(320, 240), help="image size WxH (default 320x240)")
    p.add_argument("--triangles", type=int, default=200_000, help="triangles of the stadium scene (default 200000)")
    p.add_argument("--fps", type=int, default=12)
    p.add_argument("--threads", type=int, default=None)
    p.set_defaults(func=_cmd_animate)


def teapot_path(frames, radius=30.0, scale=5.0):
    """(frames, 4, 4) poses of the teapot: once round the field, spinning and hopping.

    Examples
    --------
    >>> teapot_path(4).shape
    (4, 4, 4)
    """
    out = np.empty((frames, 4, 4))
    for f in range(frames):
        a = 2 * np.pi * f / max(frames, 1)
        spin = 2 * a + np.pi / 2
        c, s = np.cos(spin), np.sin(spin)
        m = np.eye(4)
        m[:3, :3] = scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        m[:3, 3] = (radius * np.cos(a), radius * np.sin(a), 4.0 * abs(np.sin(2 * a)))
        out[f] = m
    return out


def split_teapot(scene):
    """The stadium without the teapot, and the teapot alone (geometries named ``teapot*``), as scenes."""
    from ..scene import Scene

    parts = []
    moving = np.array([n.startswith("teapot") for n in scene.names])[scene.geom]
    for sel in (~moving, moving):
        faces = scene.faces[sel]
        used, inverse = np.unique(faces.reshape(-1), return_inverse=True)
        geom = scene.geom[sel]
        ids, new_geom = np.unique(geom, return_inverse=True)
        parts.append(Scene(scene.vertices[used], inverse.reshape(-1, 3), new_geom.astype(np.int32),
                           [scene.names[g] for g in ids]))
    return parts[0], parts[1]


def _cmd_animate(args):
    from PIL import Image

    from ..accel import REBUILD_RATIO, build
    from ..camera import Camera
    from ..demo import stadium
    from ..render import render
    from ..scene import Scene
    from . import Instances

    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    out = str(args.output)
    if not out.lower().endswith(".gif"):
        raise ValueError(f"output must end in .gif, got {out!r}")
    field, teapot = split_teapot(stadium(args.triangles))
    poses = teapot_path(args.frames)
    faces = np.concatenate([field.faces, teapot.faces + len(field.vertices)])
    geom = np.concatenate([field.geom, teapot.geom + len(field.names)])
    names = field.names + teapot.names

    def world(m):
        return np.concatenate([field.vertices, teapot.vertices @ m[:3, :3].T + m[:3, 3]])

    t0 = time.perf_counter()
    bvh = build(Scene(world(poses[0]), faces, geom, names), "bvh")
    inst = Instances([(field, None), (teapot, poses[0])])
    print(f"stadium with a moving teapot: {field.n_triangles} + {teapot.n_triangles} triangles, "
          f"{args.frames} frames of {args.size[0]}x{args.size[1]}; first builds {time.perf_counter() - t0:.2f} s "
          f"(compilation included)")
    w, h = args.size
    cam = Camera((0.0, -95.0, 48.0), (0.0, 0.0, 4.0), fov=42.0, width=w, height=h)
    lights = (np.array([[40.0, -60.0, 90.0], [-70.0, 20.0, 60.0]]), np.array([0.75, 0.3]))
    reflect = np.array([0.25 if n.split(":", 1)[-1].startswith("field") else 0.0 for n in inst.scene.names])
    O, D = cam.rays()
    print(f"{'frame':>5} {'refit ms':>9} {'cost x':>7} {'rebuild ms':>11} {'instances ms':>13} {'render ms':>10} {'same hits':>10}")
    rows, frames = [], []
    for f, m in enumerate(poses):
        v = world(m)
        r = bvh.refit(v, rebuild=False)
        t1 = time.perf_counter()
        build(Scene(v, faces, geom, names), "bvh")
        rebuild_s = time.perf_counter() - t1
        t1 = time.perf_counter()
        inst.set_transform(1, m)
        update_s = time.perf_counter() - t1
        t1 = time.perf_counter()
        # one shadow query per light: the shadow cache's per-row calls cost more than they save here
        image, _ = render(inst, cam, lights=lights, shadow_cache=False, reflectivity=reflect, threads=args.threads)
        render_s = time.perf_counter() - t1
        same = float(np.mean(bvh.intersect(O, D, threads=args.threads).hit == inst.intersect(O, D, threads=args.threads).hit))
        frames.append(Image.fromarray(image))
        rows.append((r.seconds, rebuild_s, update_s, render_s))
        flag = " (auto: rebuild)" if r.ratio > REBUILD_RATIO else ""
        print(f"{f:>5} {r.seconds * 1e3:>9.1f} {r.ratio:>7.2f} {rebuild_s * 1e3:>11.1f} {update_s * 1e3:>13.3f} "
              f"{render_s * 1e3:>10.0f} {same:>10.2%}{flag}")
    later = np.array(rows[1:] if len(rows) > 1 else rows)
    med = np.median(later, axis=0)
    print(f"median over frames 1..{len(rows) - 1 if len(rows) > 1 else 0}: refit {med[0] * 1e3:.1f} ms, rebuild "
          f"{med[1] * 1e3:.1f} ms (refit/rebuild {med[0] / max(med[1], 1e-12):.3f}), instances update "
          f"{med[2] * 1e3:.3f} ms, render {med[3] * 1e3:.0f} ms")
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(1000 / max(args.fps, 1)), loop=0)
    print(f"wrote {out}")
    return 0
