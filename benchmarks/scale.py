"""Subdivision at any scale: the structures on a small dense object in a large sparse enclosure.

Scenes (``--scenes``): ``issue:S`` is issue 17's scene, a 200k-triangle sphere of radius ``100 * S``
at the centre of a closed cylinder of radius 100 and height 200, seen by a narrow camera that fills
the image with the sphere; ``stadium:S`` is ``demo.stadium(scale=S)`` seen from its default view
(scaled with the teapot). For every structure: build seconds, bytes, depth, then closest-hit Mrays/s on
the camera rays with ``--threads`` Numba threads, repeated ``--repeats`` times round-robin over the
structures (median reported), and the per-ray counters (nodes or cells visited, triangle tests). The
closest hits are checked against the BVH's (same triangle or same distance).

Runs against any checkout of spacetrees (``PYTHONPATH``), so that old and new code can be compared in
alternating processes: ``--json`` writes the rows.

Usage::

    python benchmarks/scale.py --scenes issue:1e-4,issue:1e-6 --size 512
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

import spacetrees as st

STRUCTURES = ("bvh", "grid", "nested_grid", "octree", "kdtree")


def issue_scene(scale, triangles=200_000):
    """Issue 17's scene: sphere of radius ``100 * scale`` in a cylinder of radius 100, height 200."""
    import trimesh

    k = int(np.sqrt(triangles / 4))
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[k, k])  # (trimesh merges vertices closer than 1e-8)
    cyl = trimesh.creation.cylinder(radius=100.0, height=200.0, sections=64)
    v = np.concatenate([sphere.vertices * (100.0 * scale), cyl.vertices])
    f = np.concatenate([sphere.faces, cyl.faces + len(sphere.vertices)])
    r = 100.0 * scale
    view = {"eye": (0.0, -3.2 * r, 0.8 * r), "target": (0.0, 0.0, 0.0), "fov": 40.0}
    return st.Scene(v, f), view


def load(spec):
    name, _, s = spec.partition(":")
    scale = float(s) if s else None
    if name == "issue":
        return issue_scene(scale if scale is not None else 1e-4)
    if name == "stadium":
        scene = st.demo_scene("stadium") if scale is None else st.demo_scene("stadium", scale=scale)
        return scene, scene.default_view
    return st.load(spec), None


def camera_rays(scene, view, size):
    if view is None:
        cam = st.Camera.default_for(scene, size, size)
    else:
        cam = st.Camera(view["eye"], view["target"], fov=view.get("fov", 45.0), width=size, height=size)
    return cam.rays()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="issue:1e-4,issue:1e-6")
    ap.add_argument("--structures", default=",".join(STRUCTURES))
    ap.add_argument("--size", type=int, default=512, help="camera rays: size x size")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-seconds", type=float, default=20.0, help="skip repeats of a structure slower than this")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    import numba

    numba.set_num_threads(a.threads)
    rows = []
    for spec in a.scenes.split(","):
        scene, view = load(spec)
        O, D = camera_rays(scene, view, a.size)
        built = {}
        for name in a.structures.split(","):
            t0 = time.perf_counter()
            acc = st.build(scene, name)
            built[name] = (acc, time.perf_counter() - t0)
        ref = None
        res = {}
        for name, (acc, bt) in built.items():
            hits, stats = acc.intersect(O, D, stats=True)  # also warms the kernel
            if name == "bvh":
                ref = hits
            info = acc.info()
            res[name] = dict(scene=spec, structure=name, build_s=bt, nbytes=int(acc.nbytes),
                             depth=info.get("depth"), nodes_per_ray=float(stats.nodes.mean()),
                             tests_per_ray=float(stats.tests.mean()), times=[], hits=hits)
        for _ in range(a.repeats):
            for name, (acc, _) in built.items():
                r = res[name]
                if r["times"] and r["times"][0] > a.max_seconds:
                    continue
                t0 = time.perf_counter()
                acc.intersect(O, D)
                r["times"].append(time.perf_counter() - t0)
        for name, r in res.items():
            h = r.pop("hits")
            same = (h.prim == ref.prim) | np.isclose(h.t, ref.t, rtol=1e-9, atol=0) if ref is not None else None
            r["agree"] = float(np.mean(same)) if same is not None else None
            r["mrays"] = len(O) / statistics.median(r["times"]) / 1e6
            rows.append(r)
        bvh = res.get("bvh")
        grid = res.get("grid")
        print(f"== {spec}: {scene.n_triangles:,} triangles, {len(O):,} camera rays, {a.threads} threads, "
              f"load {os.getloadavg()[0]:.1f}")
        print(f"{'structure':12s} {'build s':>8s} {'MB':>7s} {'depth':>5s} {'nodes/ray':>9s} {'tests/ray':>9s} "
              f"{'Mrays/s':>8s} {'vs bvh':>7s} {'vs grid':>7s} {'agree':>6s}")
        for name, r in res.items():
            vb = r["mrays"] / bvh["mrays"] if bvh else float("nan")
            vg = r["mrays"] / grid["mrays"] if grid else float("nan")
            print(f"{name:12s} {r['build_s']:8.2f} {r['nbytes'] / 1e6:7.1f} {str(r['depth']):>5s} "
                  f"{r['nodes_per_ray']:9.1f} {r['tests_per_ray']:9.1f} {r['mrays']:8.3f} {vb:7.3f} {vg:7.2f} "
                  f"{r['agree']:6.4f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
