"""View-frustum culling: how many triangles the hierarchies return against the exact answer, and how fast.

1. **Superset size.** On narrow views (3 degrees, aimed at random triangles from a tenth of the
   scene's diagonal) and
   on views from inside the scene (60 degrees, eye at a random point of the bounds, random direction),
   the ratio of triangles returned by ``accel.frustum(camera)`` (BVH, octree; exact leaves and the
   plane test, ``exact=False``) to the triangles that the
   exact triangle/frustum clip finds (``brute.frustum``); the exact set is checked to be
   contained in the returned one.
2. **The aircraft carrier** (``demo_scene("carrier")``: 2,000 objects, most off screen): milliseconds
   of ``bvh.frustum`` and ``octree.frustum`` (exact leaves and the plane test) against testing every
   triangle (the same plane test,
   ``brute.frustum(exact=False)``), the exact clip of every triangle (``brute.frustum``), and a NumPy
   test of every object's box; median of ``--repeats`` alternating rounds, one thread, in wall time and
   in the thread's CPU time (which a loaded machine's preemptions do not inflate).

Usage::

    python benchmarks/frustum.py [--quick] [--only carrier|superset] [--repeats 9] [--out frustum.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

import spacetrees as st

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("SPACETREES_MESHES", ROOT.parent / "shared" / "meshes"))


def views(scene, kind, n, seed=0, size=(64, 48)):
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    diag = float(np.linalg.norm(hi - lo))
    centres = scene.triangles.mean(axis=1)
    up = np.asarray(scene.up or (0.0, 0.0, 1.0), float)
    out = []
    while len(out) < n:
        if kind == "narrow":
            target = centres[rng.integers(len(centres))]
            d = rng.normal(size=3)
            eye = target + d / np.linalg.norm(d) * 0.1 * diag
            fov = 3.0
        else:
            eye = rng.uniform(lo, hi)
            d = rng.normal(size=3)
            target = eye + d
            fov = 60.0
        if np.linalg.norm(np.cross(target - eye, up)) < 1e-6 * np.linalg.norm(target - eye):
            continue
        out.append(st.Camera(eye, target, up, fov, *size))
    return out


def object_boxes(scene):
    tris = scene.triangles
    lo, hi = tris.min(axis=1), tris.max(axis=1)
    n = len(scene.names)
    blo = np.full((n, 3), np.inf)
    bhi = np.full((n, 3), -np.inf)
    np.minimum.at(blo, scene.geom, lo)
    np.maximum.at(bhi, scene.geom, hi)
    return blo, bhi


def boxes_in_frustum(planes, blo, bhi):
    """Every object's box against every plane (NumPy): the objects not wholly behind one plane."""
    n, d = planes[:, :3], planes[:, 3]
    pos = np.where(n[None] >= 0, bhi[:, None], blo[:, None])  # (objects, planes, 3)
    return np.flatnonzero(((pos * n[None]).sum(-1) + d[None] >= 0).all(axis=1))


def superset(scenes, n_views):
    rows = []
    for name, scene in scenes:
        brute = st.build(scene, "brute")
        trees = {s: st.build(scene, s) for s in ("bvh", "octree")}
        for kind in ("narrow", "inside"):
            modes = [(s, e) for s in trees for e in (True, False)]
            ratios = {m: [] for m in modes}
            extra_on_empty = {m: 0 for m in modes}
            exact_sizes, ok = [], True
            for cam in views(scene, kind, n_views):
                exact = brute.frustum(cam)
                exact_sizes.append(len(exact))
                for s, e in modes:
                    got = trees[s].frustum(cam, exact=e)
                    ok &= bool(np.isin(exact, got).all())
                    if len(exact):
                        ratios[(s, e)].append(len(got) / len(exact))
                    else:
                        extra_on_empty[(s, e)] = max(extra_on_empty[(s, e)], len(got))
            row = {"scene": name, "triangles": scene.n_triangles, "views": kind, "n_views": n_views,
                   "exact_median": float(np.median(exact_sizes)), "exact_empty": int(np.sum(np.array(exact_sizes) == 0)),
                   "superset_ok": ok}
            for s, e in modes:
                key = f"{s}_{'exact' if e else 'plane'}"
                r = ratios[(s, e)]
                row[f"{key}_ratio_median"] = round(float(np.median(r)), 4) if r else None
                row[f"{key}_ratio_max"] = round(float(np.max(r)), 4) if r else None
                row[f"{key}_most_on_empty_views"] = extra_on_empty[(s, e)]
            rows.append(row)
            print(row, flush=True)
    return rows


def carrier(repeats, objects):
    scene = st.demo_scene("carrier", objects=objects)
    cam = st.Camera.default_for(scene, 64, 48)
    planes = cam.frustum_planes()
    brute = st.build(scene, "brute")
    bvh = st.build(scene, "bvh")
    octree = st.build(scene, "octree")
    blo, bhi = object_boxes(scene)
    runs = {
        "every triangle (plane test)": lambda: brute.frustum(cam, exact=False),
        "every triangle (exact clip)": lambda: brute.frustum(cam),
        "every object box (NumPy)": lambda: boxes_in_frustum(planes, blo, bhi),
        "bvh (exact leaves)": lambda: bvh.frustum(cam),
        "bvh (plane test)": lambda: bvh.frustum(cam, exact=False),
        "octree (exact leaves)": lambda: octree.frustum(cam),
        "octree (plane test)": lambda: octree.frustum(cam, exact=False),
    }
    for f in runs.values():
        f()
    # wall time and this thread's CPU time per call: on a loaded machine a call that is preempted
    # loses a whole time slice (~10 ms) of wall time, which its CPU time does not count
    times = {k: [] for k in runs}
    cpu = {k: [] for k in runs}
    for _ in range(repeats):
        for k, f in runs.items():
            c0 = time.thread_time()
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    exact, objs = brute.frustum(cam, geoms=True)
    out = {"triangles": scene.n_triangles, "objects": len(scene.names), "exact_triangles": len(exact),
           "exact_objects": len(objs), "load": os.getloadavg(), "threads": 1, "repeats": repeats, "ms": {}}
    for s, a in (("bvh", bvh), ("octree", octree)):
        tris, g, fs = a.frustum(cam, geoms=True, stats=True)
        out[s] = {"triangles": len(tris), "objects": len(g), "stats": fs._asdict()}
    out["objects_by_box_test"] = int(len(boxes_in_frustum(planes, blo, bhi)))
    base = statistics.median(times["every triangle (plane test)"])
    base_exact = statistics.median(times["every triangle (exact clip)"])
    base_cpu = statistics.median(cpu["every triangle (plane test)"])
    for k, v in times.items():
        med = statistics.median(v)
        med_cpu = statistics.median(cpu[k])
        out["ms"][k] = {"median": med * 1e3, "min": min(v) * 1e3, "max": max(v) * 1e3, "speedup": base / med,
                        "speedup_exact": base_exact / med, "cpu_median": med_cpu * 1e3,
                        "speedup_cpu": base_cpu / med_cpu if med_cpu > 0 else None}
        print(f"{k:30s} {med * 1e3:8.2f} ms (min {min(v) * 1e3:7.2f}, CPU {med_cpu * 1e3:7.2f})  x{base / med:.1f} "
              f"against every triangle's plane test (CPU x{base_cpu / max(med_cpu, 1e-9):.1f}), x{base_exact / med:.1f} "
              f"against its exact clip", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    ap.add_argument("--repeats", type=int, default=25)
    ap.add_argument("--only", choices=["carrier", "superset"], default=None, help="run one of the two parts")
    args = ap.parse_args()
    import numba

    numba.set_num_threads(1)
    result = {"uptime_load": os.getloadavg()}
    if args.only != "superset":
        result["carrier"] = carrier(3 if args.quick else args.repeats, 200 if args.quick else 2000)
    if args.only != "carrier":
        scenes = [("stadium", st.demo_scene("stadium", triangles=20_000 if args.quick else 200_000)),
                  ("carrier", st.demo_scene("carrier", objects=200 if args.quick else 2000))]
        if (MESHES / "bunny.obj").exists():
            scenes.append(("bunny", st.load(MESHES / "bunny.obj")))
        if (MESHES / "kitchen.ply").exists() and not args.quick:
            scenes.append(("kitchen", st.load(MESHES / "kitchen.ply")))
        result["superset"] = superset(scenes, 5 if args.quick else 20)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1, default=str))


if __name__ == "__main__":
    main()
