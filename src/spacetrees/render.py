"""A recursive ray tracer with shadow rays and shadow caching, written once for every structure.

Shading is Lambertian with an ambient term, one colour per geometry, point lights with hard shadows
and optional mirror reflection per geometry (``reflectivity``), traced recursively up to ``bounces``.

Shadow caching (Arvo and Kirk, "A survey of ray tracing acceleration techniques", in Glassner (ed.),
*An Introduction to Ray Tracing*, 1989; the lecture's "shadow object caching"): for each light, the
triangle that blocked the previous shadow ray toward that light is tested first; if it blocks this ray
too, the shadow is known without traversing the structure. Shadow rays are processed one image row at a
time, each pixel's cache being the occluder found for the pixel above it (vertically adjacent pixels
see nearly the same occluders), so that the cache works with rays processed in parallel.
"""

from __future__ import annotations

import time

import numpy as np

from . import _dask
from ._validate import check_int
from .camera import Camera, from_z_up

_PALETTE = np.array([
    [0.85, 0.85, 0.82], [0.80, 0.30, 0.25], [0.30, 0.55, 0.85], [0.35, 0.70, 0.40], [0.90, 0.75, 0.30],
    [0.65, 0.45, 0.80], [0.40, 0.75, 0.75], [0.85, 0.55, 0.35], [0.60, 0.60, 0.60], [0.75, 0.40, 0.60],
])


def default_lights(scene):
    """Two point lights above the scene: a key light and a weaker fill light, as ``(positions, intensities)``."""
    lo, hi = scene.bounds
    c = (lo + hi) / 2
    r = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
    view = scene.default_view
    if view is not None:  # light the part of the scene the default camera looks at
        c = np.asarray(view["target"], float)
        r = float(np.linalg.norm(np.asarray(view["eye"], float) - c)) * 0.8
    offsets = np.array([[0.6, -0.9, 1.4], [-1.2, -0.2, 0.8]])  # z-up; turned to the scene's up axis
    pos = c + from_z_up(offsets, scene.up or (0.0, 0.0, 1.0)) * r
    return pos, np.array([0.75, 0.3])


def render(accel, camera, *, lights=None, shadows=True, shadow_cache=True, bounces=1, reflectivity=None,
           threads=None, background=(0.08, 0.09, 0.12), client=None, tile_rows=256):
    """Ray trace ``accel.scene`` through ``camera``.

    Parameters
    ----------
    accel : Accelerator
        Any structure (all give the same image).
    camera : Camera
    lights : ((k, 3) float, (k,) float), optional
        Point light positions and intensities (default :func:`default_lights`).
    shadows : bool
        Trace shadow rays (any-hit queries) toward every light.
    shadow_cache : bool
        Test the last occluder first (see module docstring).
    bounces : int
        Depth of the recursion for reflective geometry (0: primary rays only).
    reflectivity : (g,) float, optional
        Mirror reflectivity per geometry id, in [0, 1] (default: 0.25 for a geometry named like a
        floor or field, else 0).
    threads : int, optional
        Numba threads (on a Dask worker: default the worker's threads).
    client : distributed.Client, optional
        Render on this Dask cluster: bands of ``tile_rows`` image rows are rendered on the workers
        (the structure shipped to each once, see :mod:`spacetrees._dask`) and stitched; the image is
        the local render's, pixel for pixel.
    tile_rows : int
        Rows per band with ``client``.

    Returns
    -------
    image : (height, width, 3) uint8
    stats : dict
        Ray counts per kind, shadow-cache hits, timings (with ``client``: summed over the tiles,
        ``seconds["total"]`` the wall time, and ``tiles``).

    Examples
    --------
    >>> import spacetrees as st
    >>> scene = st.demo_scene("cornell")
    >>> image, stats = st.render(st.build(scene, "bvh"), st.Camera.default_for(scene, 32, 24))
    >>> image.shape, image.dtype.name, stats["primary_rays"]
    ((24, 32, 3), 'uint8', 768)
    """
    options = dict(lights=lights, shadows=shadows, shadow_cache=shadow_cache, bounces=bounces,
                   reflectivity=reflectivity, threads=threads, background=background)
    if client is not None:  # bands of rows on the Dask workers, stitched
        t0 = time.perf_counter()
        image, stats = _dask.render_tiles(_render_rows, accel, camera, client, check_int("tile_rows", tile_rows, 1), options)
        stats["seconds"]["workers_total"] = stats["seconds"].pop("total", 0.0)
        stats["seconds"]["total"] = time.perf_counter() - t0
        return image, stats
    return _render_rows(accel, camera, 0, camera.height, **options)


def _render_rows(accel, camera, r0, r1, *, lights, shadows, shadow_cache, bounces, reflectivity, threads, background):
    """:func:`render` of image rows ``r0:r1`` only (a band: the same pixels as in the whole image)."""
    scene = accel.scene
    if lights is None:
        lights = default_lights(scene)
    lpos, lint = (np.asarray(lights[0], float).reshape(-1, 3), np.asarray(lights[1], float).reshape(-1))
    if reflectivity is None:
        reflectivity = np.array([0.25 if n.lower().startswith(("field", "floor", "ground")) else 0.0
                                 for n in scene.names])
    reflectivity = np.clip(np.asarray(reflectivity, float).reshape(-1), 0, 1)
    if len(reflectivity) < len(scene.names):
        reflectivity = np.concatenate([reflectivity, np.zeros(len(scene.names) - len(reflectivity))])
    colours = _PALETTE[np.arange(max(len(scene.names), 1)) % len(_PALETTE)]
    lo, hi = scene.bounds
    eps = 1e-5 * max(float(np.linalg.norm(hi - lo)), 1e-9)
    h, w = r1 - r0, camera.width
    O, D = camera.rays(rows=slice(r0, r1))
    n = len(O)
    pixel = np.arange(n)
    weight = np.ones(n)
    image = np.zeros((n, 3))
    stats = {"primary_rays": n, "secondary_rays": 0, "shadow_rays": 0, "shadow_cache_hits": 0,
             "shadow_traversals": 0, "seconds": {}}
    t_start = time.perf_counter()
    for depth in range(bounces + 1):
        t0 = time.perf_counter()
        hits = accel.intersect(O, D, threads=threads)
        stats["seconds"].setdefault("intersect", 0.0)
        stats["seconds"]["intersect"] += time.perf_counter() - t0
        if depth:
            stats["secondary_rays"] += len(O)
        hit = hits.hit
        image[pixel[~hit]] += weight[~hit, None] * np.asarray(background)
        if not hit.any():
            break
        pix, wgt = pixel[hit], weight[hit]
        o, d, t = O[hit], D[hit], hits.t[hit]
        nrm = hits.normal[hit]
        facing = np.einsum("ij,ij->i", nrm, d) > 0
        nrm[facing] *= -1
        p = o + d * t[:, None]
        geom = hits.geom[hit]
        base = colours[geom]
        refl = reflectivity[geom]
        local = 0.12 * base
        p_off = p + nrm * eps
        for k in range(len(lpos)):
            to_l = lpos[k] - p_off
            lambert = np.einsum("ij,ij->i", nrm, to_l) / np.maximum(np.linalg.norm(to_l, axis=1), 1e-300)
            lit = lambert > 0
            vis = np.ones(len(p), bool)
            if shadows and lit.any():
                t0 = time.perf_counter()
                idx = np.flatnonzero(lit)
                blocked = _shadow(accel, p_off[idx], to_l[idx], pix[idx], w, shadow_cache, threads, stats)
                vis[idx] = ~blocked
                stats["seconds"].setdefault("shadow", 0.0)
                stats["seconds"]["shadow"] += time.perf_counter() - t0
            local = local + (lint[k] * np.clip(lambert, 0, None) * vis)[:, None] * base
        image[pix] += (wgt * (1 - refl))[:, None] * local
        more = refl > 0
        if depth == bounces or not more.any():
            break
        d_m = d[more]
        n_m = nrm[more]
        O = p_off[more]
        D = d_m - 2 * np.einsum("ij,ij->i", d_m, n_m)[:, None] * n_m
        pixel = pix[more]
        weight = wgt[more] * refl[more]
    stats["seconds"]["total"] = time.perf_counter() - t_start
    img = np.clip(image.reshape(h, w, 3), 0, 1) ** (1 / 2.2)
    return (img * 255 + 0.5).astype(np.uint8), stats


def _shadow(accel, origins, to_light, pix, width, use_cache, threads, stats):
    """Occlusion of shadow rays ``origins + s * to_light``, s in [0, 1 - 1e-6]."""
    n = len(origins)
    stats["shadow_rays"] += n
    tmin = np.zeros(n)
    tmax = np.full(n, 1.0 - 1e-6)
    if not use_cache:
        stats["shadow_traversals"] += n
        return accel.occluded(origins, to_light, tmin, tmax, threads=threads)
    blocked = np.zeros(n, bool)
    row = pix // width
    col = pix % width
    order = np.lexsort((col, row))
    rows, starts = np.unique(row[order], return_index=True)
    ends = np.append(starts[1:], n)
    last = np.full(width, -1, np.int64)  # occluder found for the pixel above, per column
    O = np.ascontiguousarray(origins, np.float64)
    D = np.ascontiguousarray(to_light, np.float64)
    for a, b in zip(starts, ends):
        sel = order[a:b]
        cand = last[col[sel]]
        hit_cached = accel.blocks(O[sel], D[sel], cand, tmin[sel], tmax[sel], threads=threads)
        stats["shadow_cache_hits"] += int(hit_cached.sum())
        rest = sel[~hit_cached]
        occ = np.full(len(sel), -1, np.int64)
        occ[hit_cached] = cand[hit_cached]
        if len(rest):
            stats["shadow_traversals"] += len(rest)
            found = accel.occluder(O[rest], D[rest], tmin[rest], tmax[rest], threads=threads)
            occ[~hit_cached] = found
        blocked[sel] = occ >= 0
        last[:] = -1
        last[col[sel]] = occ
    return blocked


def save_image(image, path):
    """Write an (h, w, 3) uint8 image with Pillow."""
    from PIL import Image

    Image.fromarray(image).save(path)


def render_to_file(scene, path, structure="bvh", size=(512, 512), bounces=1, threads=None, dask=None, tile_rows=256):
    """``spacetrees render``: build ``structure`` over ``scene``, render it, write ``path``.

    ``dask`` is a scheduler address, or ``"local"`` for a new ``LocalCluster`` (one worker process
    per core, one thread each): the image is rendered in bands of ``tile_rows`` rows on its workers.
    """
    from .accel import build

    accel = build(scene, structure)
    cam = Camera.default_for(scene, width=size[0], height=size[1])
    if dask is None:
        image, stats = render(accel, cam, bounces=bounces, threads=threads)
    else:
        client = _dask.client(dask)
        try:
            print(f"dask: {_dask.describe(client)}")
            image, stats = render(accel, cam, bounces=bounces, threads=threads, client=client, tile_rows=tile_rows)
        finally:
            _dask.close(client, dask)
        print(f"dask: {stats['tiles']} tiles of {tile_rows} rows; structure copies per worker "
              f"{sorted(stats.get('transfers', {}).values())}")
    save_image(image, path)
    s = stats["seconds"]
    print(f"{structure}: built in {accel.build_seconds:.3f} s; rendered {size[0]}x{size[1]} in {s['total']:.3f} s "
          f"({stats['primary_rays']} primary, {stats['secondary_rays']} reflected, {stats['shadow_rays']} shadow rays; "
          f"shadow cache answered {stats['shadow_cache_hits']}); wrote {path}")
    return image, stats


#: ``spacetrees demo`` renders with a structure only when the cost model ``n*B + m*I`` (``n`` nodes and
#: ``m`` triangle tests per ray, counted on a subset of the rays first) predicts that its primary rays
#: take less than this many seconds on one core; slower ones are measured on the subset alone.
DEMO_FULL_SECONDS = 2.0
#: Cost-model constants for that prediction (seconds per node visit and per triangle test; the fit of
#: ``spacetrees bench`` gives 4.7-6.2 ns and 6.8-7.5 ns on a 2-core EPYC).
DEMO_B, DEMO_I = 6e-9, 7.5e-9
#: Rays (spread over the image) on which every structure's work is counted first.
DEMO_SUBSET = 8192


def run_demo(scene_name="stadium", path="demo.png", size=(512, 384), structures=None, threads=None, warm_up=True):
    """``spacetrees demo``: build every structure over a built-in scene, render it, print a table.

    Every structure renders the same image (checked pixel for pixel against the BVH's image, so the
    table doubles as an agreement test), and its build time, memory, primary-ray throughput and
    per-ray work (nodes or cells visited, triangle tests) are printed. A structure whose primary rays
    the cost model predicts to take longer than :data:`DEMO_FULL_SECONDS` (from its work counted on
    :data:`DEMO_SUBSET` rays spread over the image; e.g. the uniform grid on the teapot in a stadium,
    ~10,000 triangle tests per ray) is measured on that subset only, its hits compared with the BVH's
    on the same rays, and the table says so. With ``warm_up`` a second process compiles the same
    structures' kernels in the reverse order (:mod:`spacetrees._warmup`), so that a first run on a
    machine compiles on both cores.

    Returns
    -------
    list of dict
        One row per structure (``structure``, ``build_s``, ``MB``, ``Mrays_s``, ``rays``, ``nodes``,
        ``tests``, ``render_s``, ``cache``, ``image``; or ``error``).
    """
    from tqdm import tqdm

    from .accel import build, structure_class, structures as all_structures
    from ._warmup import start_background
    from .demo import demo_scene

    names = structures or [s for s in all_structures() if s != "brute"]
    if "bvh" in names:  # render with the BVH first so the others are compared with it
        names = ["bvh"] + [s for s in names if s != "bvh"]
    # the second core compiles the same kernels from the other end of the list (see _warmup)
    helper = start_background([s for s in reversed(names) if s != "bsp"]) if warm_up else None
    scene = demo_scene(scene_name)
    cam = Camera.default_for(scene, width=size[0], height=size[1])
    O, D = cam.rays()
    O = np.broadcast_to(O, D.shape)
    n = len(D)
    sub = np.unique(np.linspace(0, n - 1, min(n, DEMO_SUBSET)).astype(np.int64))
    print(f"scene {scene_name}: {scene.n_triangles} triangles, {len(scene.names)} geometries; "
          f"image {size[0]}x{size[1]}, shadow rays toward 2 lights, 1 mirror bounce")
    rows = []
    reference = None
    reference_hits = None
    bar = tqdm(names, desc="structures", unit="structure")
    for name in bar:
        bar.set_postfix_str(name)
        limit = getattr(structure_class(name), "BENCH_MAX_TRIANGLES", None)
        if limit is not None and scene.n_triangles > limit and structures is None:
            rows.append({"structure": name, "error": f"skipped: builds slowly above {limit} triangles "
                         f"(ask for it with --structures {name}, or use --scene cornell)"})
            continue
        try:
            accel = build(scene, name)
        except Exception as exc:  # report and go on: one broken structure must not hide the others
            rows.append({"structure": name, "error": f"{type(exc).__name__}: {exc}"})
            continue
        Os, Ds = np.ascontiguousarray(O[sub]), D[sub]
        sub_hits, st = accel.intersect(Os, Ds, stats=True, threads=threads)  # (compiles on first use)
        predicted = n * (DEMO_B * st.nodes.mean() + DEMO_I * st.tests.mean())
        full = predicted <= DEMO_FULL_SECONDS
        if full:
            accel.intersect(O[:64], D[:64], threads=threads)
            t0 = time.perf_counter()
            accel.intersect(O, D, threads=threads)
            primary = time.perf_counter() - t0
            _, st = accel.intersect(O, D, stats=True, threads=threads)
        else:
            t0 = time.perf_counter()
            accel.intersect(Os, Ds, threads=threads)
            primary = time.perf_counter() - t0
        row = {"structure": name, "build_s": accel.build_seconds, "MB": accel.nbytes / 1e6,
               "Mrays_s": len(st.nodes) / max(primary, 1e-9) / 1e6, "rays": len(st.nodes),
               "nodes": float(st.nodes.mean()), "tests": float(st.tests.mean())}
        if reference_hits is None:
            reference_hits = sub_hits
        if full:
            image, rstats = render(accel, cam, threads=threads)
            row["render_s"] = rstats["seconds"]["total"]
            row["cache"] = rstats["shadow_cache_hits"] / max(1, rstats["shadow_rays"])
            if reference is None:
                reference = image
                save_image(image, path)
                row["image"] = "reference"
            else:
                diff = np.any(image != reference, axis=-1).mean()
                row["image"] = "identical" if diff == 0 else f"{100 * diff:.3f}% px differ"
        else:
            same = np.array_equal(sub_hits.prim, reference_hits.prim)
            row["image"] = (f"not rendered (slow); hits {'identical' if same else 'DIFFER'} on {len(sub)} rays")
        rows.append(row)
    if helper is not None:
        helper.join(timeout=0.5)
        if helper.is_alive():
            helper.terminate()
    if reference is None:
        print("no structure rendered the image")
    _print_table(rows, n)
    if reference is not None:
        print(f"wrote {path}")
    return rows


def _print_table(rows, n_rays):
    head = (f"{'structure':<12} {'build s':>8} {'MB':>8} {'Mrays/s':>8} {'rays':>7} {'nodes/ray':>10} {'tests/ray':>10} "
            f"{'render s':>9} {'shadow cache':>12}  image")
    print(head)
    print("-" * len(head))
    for r in rows:
        if "error" in r:
            print(f"{r['structure']:<12} {r['error'] if r['error'].startswith('skipped') else 'failed: ' + r['error']}")
            continue
        render_s = f"{r['render_s']:>9.3f}" if "render_s" in r else f"{'-':>9}"
        cache = f"{100 * r['cache']:>11.1f}%" if "cache" in r else f"{'-':>12}"
        print(f"{r['structure']:<12} {r['build_s']:>8.3f} {r['MB']:>8.1f} {r['Mrays_s']:>8.2f} {r['rays']:>7} "
              f"{r['nodes']:>10.1f} {r['tests']:>10.1f} {render_s} {cache}  {r['image']}")
    print(f"(Mrays/s, nodes and tests over the 'rays' column: all {n_rays} camera rays, or a subset spread over the "
          f"image for a structure too slow to render here)")
