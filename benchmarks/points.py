"""Closest point on a mesh: spacetrees' structures against Open3D's ``RaycastingScene.compute_closest_points``.

The same query points (uniform in the scene bounds enlarged by ``--pad`` of their extent on every side)
for everyone, in one process, ``--threads`` threads each (Numba threads for spacetrees, ``nthreads`` for
Open3D); after one untimed warm-up call each, the runs alternate between the contestants ``--repeats``
times and the medians are reported. Distances of the float64 structures are checked against the
brute-force float64 oracle on ``--check`` of the points (relative difference), and Open3D's (float32)
against the same oracle. Prints a table and writes ``OUT/points.json``.

    python benchmarks/points.py [--points 1000000] [--scenes stadium,armadillo] [--structures bvh]
                                [--threads 2] [--repeats 5] [--check 2000] [--out bench-results]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import spacetrees as st

MESHES = Path(os.environ.get("SPACETREES_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))


def load_scene(name):
    if name == "stadium":
        return st.demo_scene("stadium")
    for folder in (MESHES, Path("/work/shared/meshes")):
        for ext in (".obj", ".ply", ".stl"):
            if (folder / f"{name}{ext}").exists():
                return st.load(folder / f"{name}{ext}")
    raise SystemExit(f"mesh {name!r} not found in {MESHES}")


def query_points(scene, n, pad, seed=0):
    lo, hi = scene.bounds
    ext = hi - lo
    return np.random.default_rng(seed).uniform(lo - pad * ext, hi + pad * ext, (n, 3))


class Open3DClosest:
    NAME = "open3d"

    def __init__(self, scene, threads):
        import open3d as o3d

        self.o3d = o3d
        self.threads = threads
        self.version = o3d.__version__
        t0 = time.perf_counter()
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
        self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(scene.vertices, np.float32)),
                                 o3d.core.Tensor(np.ascontiguousarray(scene.faces, np.uint32)))
        self.prepare(np.zeros((1, 3)))
        self.query()
        self.build_seconds = time.perf_counter() - t0

    def prepare(self, P):
        self.P = self.o3d.core.Tensor(np.ascontiguousarray(P, np.float32))

    def query(self):
        r = self.scene.compute_closest_points(self.P, nthreads=self.threads)
        return r["points"].numpy(), r["primitive_ids"].numpy()


class SpacetreesClosest:
    def __init__(self, scene, structure, dtype, threads):
        self.NAME = f"{structure}/{dtype}"
        self.threads = threads
        self.accel = st.build(scene, structure, dtype=dtype)
        self.build_seconds = self.accel.build_seconds

    def prepare(self, P):
        self.P = P

    def query(self):
        r = self.accel.closest_point(self.P, threads=self.threads)
        return r.points, r.prim


def run(args):
    out = {"machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                       "load": os.getloadavg()}, "threads": args.threads, "points": args.points, "rows": []}
    try:
        cpu = [ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")][0]
        out["machine"]["cpu"] = cpu
    except (OSError, IndexError):
        pass
    print(f"# {out['machine']['cpu']}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; "
          f"{args.points} points, {args.threads} threads each, median of {args.repeats}")
    for name in args.scenes.split(","):
        scene = load_scene(name)
        P = query_points(scene, args.points, args.pad)
        contestants = [SpacetreesClosest(scene, s, d, args.threads)
                       for s in args.structures.split(",") for d in args.dtypes.split(",")]
        if not args.no_open3d:
            contestants.append(Open3DClosest(scene, args.threads))
        for c in contestants:
            c.prepare(P[:1000])
            c.query()  # warm-up (compiles or loads the cache)
            c.prepare(P)
        times = {c.NAME: [] for c in contestants}
        results = {}
        for _ in range(args.repeats):
            for c in contestants:
                t0 = time.perf_counter()
                results[c.NAME] = c.query()
                times[c.NAME].append(time.perf_counter() - t0)
        # accuracy on a subset against the float64 brute-force oracle
        sub = P[:: max(1, len(P) // args.check)][: args.check]
        ref = st.build(scene, "brute").closest_point(sub).distance
        idx = np.arange(0, len(P), max(1, len(P) // args.check))[: args.check]
        o3d_med = statistics.median(times["open3d"]) if "open3d" in times else None
        for c in contestants:
            pts = np.asarray(results[c.NAME][0], np.float64)[idx]
            d = np.linalg.norm(pts - sub, axis=1)
            rel = float(np.max(np.abs(d - ref) / np.maximum(ref, 1e-300)))
            med = statistics.median(times[c.NAME])
            row = {"scene": name, "triangles": scene.n_triangles, "who": c.NAME, "build_s": c.build_seconds,
                   "median_s": med, "times": times[c.NAME], "Mpoints_per_s": len(P) / med / 1e6,
                   "max_rel_err_vs_oracle": rel, "checked": len(sub),
                   "x_open3d": (o3d_med / med) if o3d_med else None, "load": os.getloadavg()[0]}
            out["rows"].append(row)
            ratio = f"{row['x_open3d']:.2f}x" if row["x_open3d"] else "-"
            print(f"{name:10s} {scene.n_triangles:8d} {c.NAME:14s} build {c.build_seconds:6.2f} s  query {med:7.3f} s "
                  f"({row['Mpoints_per_s']:.2f} Mpts/s, min {min(times[c.NAME]):.3f})  vs open3d {ratio:>6s}  "
                  f"max rel err {rel:.1e}  load {row['load']:.2f}", flush=True)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "points.json").write_text(json.dumps(out, indent=1))
    return out


def compat(args):
    """Per-ray time of spacetrees.compat.trimesh's ``intersects_location`` (all hits) against trimesh's own
    exact ``ray_triangle`` on the same random rays (rtree is not installed here: its broad phase, the
    triangles whose boxes meet the ray's box, is answered by a NumPy box filter with the same result)."""
    import trimesh
    from trimesh.ray import ray_triangle

    from spacetrees.compat.trimesh import RayMeshIntersector

    class BoxTree:
        def __init__(self, mesh):
            self.lo = mesh.triangles.min(axis=1)
            self.hi = mesh.triangles.max(axis=1)
            self.bounds = np.concatenate([self.lo.min(axis=0), self.hi.max(axis=0)])

        def intersection(self, box):
            box = np.asarray(box, float)
            return np.flatnonzero(np.all(self.lo <= box[3:], axis=1) & np.all(self.hi >= box[:3], axis=1)).tolist()

    for name in args.scenes.split(","):
        scene = load_scene(name)
        mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
        rng = np.random.default_rng(1)
        lo, hi = scene.bounds
        n = args.points
        O = rng.uniform(lo, hi, (n, 3))
        D = rng.normal(size=(n, 3))
        ours = RayMeshIntersector(mesh)
        ours.intersects_location(O[:100], D[:100])  # build + compile
        t_ours = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            loc, ray, tri = ours.intersects_location(O, D)
            t_ours.append((time.perf_counter() - t0) / n)
        k = min(n, args.compat_rays)
        tree = BoxTree(mesh)
        t0 = time.perf_counter()
        rt, rr, rl = ray_triangle.ray_triangle_id(mesh.triangles, O[:k], D[:k], triangles_normal=mesh.face_normals,
                                                  tree=tree, multiple_hits=True)
        t_ref = (time.perf_counter() - t0) / k
        same = set(zip(rr.tolist(), rt.tolist())) == set(zip(ours.intersects_id(O[:k], D[:k], max_hits=10**6)[1].tolist(),
                                                              ours.intersects_id(O[:k], D[:k], max_hits=10**6)[0].tolist()))
        med = statistics.median(t_ours)
        print(f"{name:10s} compat intersects_location: {med * 1e6:8.2f} us/ray over {n} rays ({args.threads or 'all'} threads);"
              f" trimesh ray_triangle {t_ref * 1e6:10.1f} us/ray over {k} rays: {t_ref / med:,.0f}x; same hits: {same};"
              f" load {os.getloadavg()[0]:.2f}", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=1_000_000)
    p.add_argument("--scenes", default="stadium,armadillo")
    p.add_argument("--structures", default="bvh")
    p.add_argument("--dtypes", default="float32,float64")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--pad", type=float, default=0.1, help="bounds enlarged by this fraction of the extent per side")
    p.add_argument("--check", type=int, default=2000, help="points checked against the brute-force oracle")
    p.add_argument("--no-open3d", action="store_true")
    p.add_argument("--quick", action="store_true", help="100k points, 3 repeats")
    p.add_argument("--out", default="bench-results")
    p.add_argument("--compat", action="store_true",
                   help="instead: per-ray time of spacetrees.compat.trimesh against trimesh's ray_triangle")
    p.add_argument("--compat-rays", type=int, default=200, help="rays given to trimesh's ray_triangle")
    args = p.parse_args(argv)
    if args.quick:
        args.points, args.repeats = min(args.points, 100_000), 3
    if args.compat:
        import numba

        numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
        compat(args)
        return
    run(args)


if __name__ == "__main__":
    main()
