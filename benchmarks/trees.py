"""Octree and k-d tree against the BVH (and the uniform grid, and Embree) on the same rays, same run.

For every scene: camera rays (``--camera`` squared, default 1024x1024) and random rays (``--random``,
default 1M; origins uniform in the padded bounds, directions uniform on the sphere). For every
structure: build seconds, bytes per triangle, depth and node counts, then closest-hit Mrays/s with
``--threads`` Numba threads (default 2), repeated ``--repeats`` times round-robin over all structures
(so that load on the machine hits every structure alike) and reported as the median, plus per-ray
counters (nodes or cells visited, triangle tests, mailbox skips) and the fraction of rays whose
closest hit agrees with the BVH's (same triangle, or same distance). The octree is swept over
``max_leaf_size`` x ``max_depth`` on the sweep scenes to justify its defaults; the k-d tree is run
with the SAH and the spatial median. Embree (``embreex``, one thread: its ``run`` holds the GIL) gives
its build seconds and single-thread Mrays/s on the camera rays.

Usage::

    python benchmarks/trees.py --out trees.json           # full run
    python benchmarks/trees.py --quick --out quick.json   # small rays and scenes, a minute or two
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import spacetrees as st

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("SPACETREES_MESHES", ROOT.parent / "shared" / "meshes"))
REAL = ["bunny.obj", "dragon.obj", "armadillo.obj", "buddha.obj"]


def load_scene(name, quick):
    if name == "sphere":
        return st.demo_scene("sphere", triangles=80_000 if quick else 1_300_000)
    if name == "stadium":
        return st.demo_scene("stadium", triangles=50_000 if quick else 200_000)
    path = MESHES / name
    if not path.exists():
        return None
    return st.load(path)


def random_rays(scene, n, seed=0, pad=0.2):
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    ext = np.maximum(hi - lo, 1e-3)
    return rng.uniform(lo - pad * ext, hi + pad * ext, (n, 3)), rng.normal(size=(n, 3))


def configs(scene_name, sweep, grids):
    out = [("bvh", "bvh", {}), ("kdtree-sah", "kdtree", {}), ("kdtree-median", "kdtree", {"method": "median"})]
    if sweep:
        for leaf in (4, 8, 16):
            for depth in (12, 16, 20):
                out.append((f"octree-L{leaf}-D{depth}", "octree", {"max_leaf_size": leaf, "max_depth": depth}))
    else:
        out.append(("octree", "octree", {}))
    for g in grids:
        out.append((g, g, {}))
    return out


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    fn(*args, **kw)
    return time.perf_counter() - t0


def embree_numbers(scene, O, D):
    try:
        from spacetrees.bench.peers import Embree
    except ImportError as exc:  # pragma: no cover
        return {"available": False, "reason": str(exc)}
    peer = Embree()
    if not peer.available:
        return {"available": False, "reason": peer.reason}
    tris = scene.vertices[scene.faces].astype(np.float32)
    build = peer.build(tris)
    O32 = np.ascontiguousarray(O, np.float32)
    D32 = np.ascontiguousarray(D, np.float32)
    secs = [timed(peer.closest, O32, D32) for _ in range(3)]
    return {"available": True, "version": peer.version, "build_seconds": build,
            "camera_mrays_1thread": len(O) / statistics.median(secs) / 1e6,
            "bytes_per_triangle": None, "note": "Embree's memory is not exposed by embreex"}


def bench_scene(name, args):
    scene = load_scene(name, args.quick)
    if scene is None:
        print(f"# {name}: not found in {MESHES}, skipped", flush=True)
        return None
    side = args.camera
    cam = st.Camera.default_for(scene, side, side)
    ray_sets = {"camera": cam.rays(), "random": random_rays(scene, args.random, seed=1)}
    grids = [g for g in ("grid", "nested_grid") if g in st.structures()]
    sweep = name in args.sweep
    result = {"scene": name, "triangles": int(scene.n_triangles), "rays": {k: len(v[0]) for k, v in ray_sets.items()},
              "structures": {}}
    built = {}
    for label, structure, opts in configs(name, sweep, grids):
        accel = st.build(scene, structure, **opts)
        info = accel.info()
        keep = {k: info[k] for k in ("build_seconds", "nbytes", "bytes_per_triangle", "depth", "nodes", "leaves",
                                     "references_per_triangle", "mean_leaf_size", "cells") if k in info}
        keep["options"] = info["options"]
        result["structures"][label] = keep
        accel.intersect(*[a[:256] for a in ray_sets["camera"]], threads=args.threads)  # compile / warm up
        built[label] = accel
        print(f"# {name}: built {label} in {info['build_seconds']:.2f} s, {info['bytes_per_triangle']:.0f} B/tri",
              flush=True)
    reference = {k: built["bvh"].intersect(*v, threads=args.threads) for k, v in ray_sets.items()}
    times = {label: {k: [] for k in ray_sets} for label in built}
    for _ in range(args.repeats):
        for label, accel in built.items():
            for k, (O, D) in ray_sets.items():
                times[label][k].append(timed(accel.intersect, O, D, threads=args.threads))
    for label, accel in built.items():
        entry = result["structures"][label]
        for k, (O, D) in ray_sets.items():
            hits, stats = accel.intersect(O, D, stats=True, threads=args.threads)
            ref = reference[k]
            agree = (hits.prim == ref.prim) | (hits.t == ref.t)
            s = stats.summary()
            entry[k] = {
                "mrays_per_s": len(O) / statistics.median(times[label][k]) / 1e6,
                "seconds": times[label][k],
                "nodes_per_ray": s["nodes"], "tests_per_ray": s["tests"], "mailbox_skips_per_ray": s["mailbox_skips"],
                "hit_fraction": float(hits.hit.mean()), "agrees_with_bvh": float(agree.mean()),
            }
    if not args.no_embree:
        result["embree"] = embree_numbers(scene, *ray_sets["camera"])
    del built
    return result


def bars(results):
    out = {}
    for r in results:
        s = r["structures"]
        if "kdtree-sah" in s:
            out[f"{r['scene']}: kdtree-sah / bvh closest-hit (camera, random)"] = [
                round(s["kdtree-sah"][k]["mrays_per_s"] / s["bvh"][k]["mrays_per_s"], 3) for k in ("camera", "random")]
        if r["scene"] == "stadium" and "grid" in s:
            octs = [k for k in s if k.startswith("octree")]
            default = "octree-L8-D16" if "octree-L8-D16" in s else octs[0]
            out["stadium: octree(default) / grid closest-hit (camera, random)"] = [
                round(s[default][k]["mrays_per_s"] / s["grid"][k]["mrays_per_s"], 3) for k in ("camera", "random")]
    return out


def table(results):
    lines = []
    for r in results:
        lines.append(f"\n== {r['scene']} ({r['triangles']} triangles; rays: {r['rays']})")
        lines.append(f"{'structure':<20}{'build s':>9}{'B/tri':>8}{'depth':>6}{'cam Mr/s':>10}{'nodes':>8}"
                     f"{'tests':>8}{'skips':>7}{'rnd Mr/s':>10}{'nodes':>8}{'tests':>8}{'agree':>8}")
        for label, e in r["structures"].items():
            c, q = e["camera"], e["random"]
            lines.append(f"{label:<20}{e['build_seconds']:>9.2f}{e['bytes_per_triangle']:>8.0f}{e.get('depth', 0):>6}"
                         f"{c['mrays_per_s']:>10.3f}{c['nodes_per_ray']:>8.1f}{c['tests_per_ray']:>8.2f}"
                         f"{c['mailbox_skips_per_ray']:>7.2f}{q['mrays_per_s']:>10.3f}{q['nodes_per_ray']:>8.1f}"
                         f"{q['tests_per_ray']:>8.2f}{min(c['agrees_with_bvh'], q['agrees_with_bvh']):>8.4f}")
        emb = r.get("embree")
        if emb and emb.get("available"):
            lines.append(f"{'embree (1 thread)':<20}{emb['build_seconds']:>9.2f}{'n/a':>8}{'':>6}"
                         f"{emb['camera_mrays_1thread']:>10.3f}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small scenes and few rays")
    p.add_argument("--out", default="trees.json", help="JSON output file")
    p.add_argument("--scenes", default=None, help="comma-separated (default: sphere, stadium and the real meshes)")
    p.add_argument("--sweep", default="stadium", help="scenes with the octree parameter sweep")
    p.add_argument("--camera", type=int, default=None, help="camera image side (default 1024, quick 128)")
    p.add_argument("--random", type=int, default=None, help="random rays (default 1M, quick 20k)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats (default 3, quick 2)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--no-embree", action="store_true")
    args = p.parse_args(argv)
    args.camera = args.camera or (128 if args.quick else 1024)
    args.random = args.random or (20_000 if args.quick else 1_000_000)
    args.repeats = args.repeats or (2 if args.quick else 3)
    args.sweep = set(args.sweep.split(",")) if args.sweep else set()
    names = args.scenes.split(",") if args.scenes else (["stadium", "bunny.obj"] if args.quick
                                                        else ["sphere", "stadium"] + REAL)
    # compile every kernel first, so that no build time below includes Numba compilation
    tiny = st.demo_scene("cornell")
    for label, structure, opts in configs("warm-up", False, [g for g in ("grid", "nested_grid") if g in st.structures()]):
        accel = st.build(tiny, structure, **opts)
        o, d = st.Camera.default_for(tiny, 8, 8).rays()
        accel.intersect(o, d, threads=args.threads)
        accel.intersect(o, d, stats=True, threads=args.threads)
    results = []
    t0 = time.perf_counter()
    for name in names:
        r = bench_scene(name, args)
        if r is not None:
            results.append(r)
            print(table([r]), flush=True)
    out = {
        "benchmark": "trees", "quick": args.quick, "threads": args.threads, "repeats": args.repeats,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0],
                    "loadavg_at_end": os.getloadavg()},
        "seconds": time.perf_counter() - t0, "results": results, "bars": bars(results),
    }
    Path(args.out).write_text(json.dumps(out, indent=1))
    print("\nbars:", json.dumps(out["bars"], indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
