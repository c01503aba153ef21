"""``spacetrees render whitted`` (and ``render MESH --whitted``): the Whitted tracer on the command line,
with ``--compare-caches`` to measure the shadow and last-hit caches against no cache."""

from __future__ import annotations

import time

import numpy as np


def add_render_arguments(parser):
    """Add the Whitted tracer's options to the ``render`` command's parser."""
    g = parser.add_argument_group("Whitted tracer (the built-in scene 'whitted', or any mesh with --whitted)")
    g.add_argument("--whitted", action="store_true",
                   help="trace MESH with the Whitted tracer (materials from its MTL file, --material)")
    g.add_argument("--depth", type=int, default=5, help="maximum recursion depth (default 5)")
    g.add_argument("--spp", type=int, default=1, help="jittered samples per pixel (default 1)")
    g.add_argument("--min-weight", type=float, default=0.01,
                   help="adaptive cut-off: rays weighing less are not traced (default 0.01)")
    g.add_argument("--material", action="append", default=[], metavar="NAME:FIELD=VALUE,...",
                   help="set a geometry's material, e.g. teapot:mirror=0.8,colour=0.9/0.2/0.1 (fields: "
                        "diffuse, ambient, specular, shininess, reflectivity, transparency, ior, smooth); repeatable")
    g.add_argument("--light", action="append", default=[], metavar="point:X,Y,Z[:R,G,B]",
                   help="a light (point:x,y,z or sun:dx,dy,dz, optional colour); repeatable, replaces the scene's")
    g.add_argument("--shadow-cache", choices=("object", "triangle", "off"), default="object",
                   help="shadow caching granularity (default object)")
    g.add_argument("--no-primary-cache", dest="primary_cache", action="store_false",
                   help="no last-hit cache for camera rays")
    g.add_argument("--compare-caches", type=int, default=0, metavar="REPEATS",
                   help="also time the caches against no cache, REPEATS times each (alternating), and check the images")


def _scene_materials_lights(args):
    from .._cliargs import scene_arg
    from .materials import Materials, materials_from_file, parse_light, parse_material
    from .scene import whitted_scene

    if args.mesh == "whitted":
        scene, materials, lights = whitted_scene()
    else:
        scene = scene_arg(args.mesh)
        from ..demo import demo_scenes

        materials = Materials(scene.names) if args.mesh in demo_scenes() else materials_from_file(args.mesh, scene)
        lights = None
    for spec in args.material:
        name, fields = parse_material(spec)
        materials.set(name, **fields)
    if args.light:
        lights = [parse_light(x) for x in args.light]
    return scene, materials, lights


def run_render(args):
    """Render ``args.mesh`` with the Whitted tracer and write ``args.output``."""
    from ..accel import build
    from ..camera import Camera
    from ..render import save_image
    from .tracer import render

    scene, materials, lights = _scene_materials_lights(args)
    accel = build(scene, args.structure)
    cam = Camera.default_for(scene, width=args.size[0], height=args.size[1])
    opts = dict(depth=args.depth, spp=args.spp, min_weight=args.min_weight, threads=args.threads)
    t0 = time.perf_counter()
    image, st = render(accel, cam, materials, lights, shadow_cache=args.shadow_cache,
                       primary_cache=args.primary_cache, progress=True, **opts)
    wall = time.perf_counter() - t0
    save_image(image, args.output)
    print(f"{args.structure}: built {scene.n_triangles} triangles in {accel.build_seconds:.3f} s; rendered "
          f"{args.size[0]}x{args.size[1]} x {args.spp} spp, depth {args.depth}, in {wall:.2f} s "
          f"({st['primary_rays']} camera, {st['reflected_rays']} reflected, {st['refracted_rays']} refracted, "
          f"{st['shadow_rays']} shadow rays; {st['total_internal_reflections']} total internal reflections; "
          f"{st['cut_by_weight']} rays cut by weight, {st['cut_by_depth']} by depth)")
    print(f"shadow cache ({args.shadow_cache}): answered {st['shadow_cache_hits']} of {st['shadow_rays']} shadow rays "
          f"({100 * st['shadow_cache_share']:.1f}%; {st['shadow_blocked']} were in shadow); last-hit cache: "
          f"{st['primary_cache_hits']} of {st['primary_rays']} camera rays met the cached triangle; "
          f"wrote {args.output}")
    if args.compare_caches:
        rows = compare_caches(accel, cam, materials, lights, repeats=args.compare_caches, **opts)
        print_comparison(rows)
    return 0


#: The configurations :func:`compare_caches` times: (label, shadow_cache, primary_cache).
CONFIGS = (("no cache", "off", False), ("shadow: triangle", "triangle", False), ("shadow: object", "object", False),
           ("last-hit (camera rays)", "off", True))


def compare_caches(accel, camera, materials, lights, repeats=5, **options):
    """Time the Whitted render with each cache against none, ``repeats`` times each, alternating.

    Returns
    -------
    list of dict
        Per configuration: ``label``, the median ``total_s``, ``shadow_s`` and ``primary_s``, the cache's
        ``answered`` count and ``share`` of its rays, the structure's ``work`` per phase in one extra run
        (``stats["work"]`` of :func:`~spacetrees.whitted.render`), and ``identical`` (the image equals
        the no-cache image).
    """
    from .tracer import render

    times = {c[0]: [] for c in CONFIGS}
    images, stats = {}, {}
    for _ in range(repeats):
        for label, sc, pc in CONFIGS:
            img, st = render(accel, camera, materials, lights, shadow_cache=sc, primary_cache=pc, **options)
            times[label].append((st["seconds"]["total"], st["seconds"]["shadow"], st["seconds"]["primary"]))
            images[label], stats[label] = img, st
    rows = []
    for label, sc, pc in CONFIGS:
        _, wst = render(accel, camera, materials, lights, shadow_cache=sc, primary_cache=pc, work=True, **options)
        med = np.median(np.array(times[label]), axis=0)
        st = stats[label]
        answered = st["primary_cache_hits"] if pc else st["shadow_cache_hits"]
        of = st["primary_rays"] if pc else st["shadow_rays"]
        rows.append({"label": label, "total_s": float(med[0]), "shadow_s": float(med[1]), "primary_s": float(med[2]),
                     "answered": answered, "of": of, "share": answered / max(1, of),
                     "blocked": st["shadow_blocked"], "work": wst["work"],
                     "identical": bool(np.array_equal(images[label], images[CONFIGS[0][0]]))})
    return rows


def print_comparison(rows):
    """Print :func:`compare_caches`'s rows as a table."""
    base = rows[0]
    print(f"{'configuration':<24} {'total s':>8} {'shadow s':>9} {'camera s':>9} {'answered':>18} "
          f"{'shadow nodes':>13} {'tests':>9} {'camera nodes':>13} {'tests':>9}  image")
    for r in rows:
        sw, cw = r["work"]["shadow"], r["work"]["primary"]
        print(f"{r['label']:<24} {r['total_s']:>8.3f} {r['shadow_s']:>9.3f} {r['primary_s']:>9.3f} "
              f"{r['answered']:>9} ({100 * r['share']:>5.1f}%) {sw['nodes']:>13} {sw['tests']:>9} "
              f"{cw['nodes']:>13} {cw['tests']:>9}  {'identical' if r['identical'] else 'DIFFERS'}")
    print(f"(medians; 'answered': shadow rays the shadow cache settled ({base['blocked']} of {base['of']} shadow rays "
          f"are in shadow), or camera rays that met the cached triangle; nodes/tests: the structure's work on "
          f"shadow and camera rays, the caches' own tests included)")
