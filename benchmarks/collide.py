"""Collision and distance against python-fcl (BVHModel, OBBRSS) on the lecture's torus and sphere.

    python benchmarks/collide.py [--quick] [--repeats 7] [--poses 10000] [--out bench-results] [--stages]

Scene: a torus of ~100k triangles (major radius 1, tube 0.3) and a sphere of ~100k triangles (radius
0.5) at five poses of the sphere's centre. Per pose: ``collide`` first contact (single thread; also
through a prepared ``Collider(a, b)``, the thin path), every
contact (checked pair for pair against the brute-force triangle/triangle oracle), ``distance``
(checked against the brute-force gap), each against fcl on the same meshes in the same run, timings
alternated and the median of ``--repeats`` taken; then ``collide_many`` over random poses near the
torus (2 threads) against a loop of fcl calls (one thread), same answers. Writes ``collide.json``.
``--stages`` prints only where the time of one first-contact call goes (a compiled call with the
same arguments that does nothing, the entry point alone, ``Collider``, ``collide``, fcl), 10k calls each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import spacetrees as st
from spacetrees.collide import brute_collide, brute_distance

POSES = {"shallow (1.7,0,0)": (1.7, 0, 0), "deep (1,0,0)": (1.0, 0, 0), "gap 0.01 (1.81,0,0)": (1.81, 0, 0),
         "hole (0,0,0)": (0.0, 0, 0), "far (5,0,0)": (5.0, 0, 0)}


def torus(R=1.0, r=0.3, nu=317, nv=158):
    """Torus around z: ``2 nu nv`` triangles (~100k by default)."""
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    P = np.stack([(R + r * np.cos(V)) * np.cos(U), (R + r * np.cos(V)) * np.sin(U), r * np.sin(V)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return P, F


def sphere(radius=0.5, n=224):
    """UV sphere, ``~2 n (n-1)`` triangles... through trimesh (``count=[n, n]``)."""
    import trimesh

    m = trimesh.creation.uv_sphere(radius, count=[n, n])
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def fcl_model(v, f):
    import fcl

    m = fcl.BVHModel()
    m.beginModel(len(v), len(f))
    m.addSubModel(np.asarray(v, np.float64), np.asarray(f, np.int32))
    m.endModel()
    return m


def _median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _per_call_ns(fn, n=10000, rounds=7):
    """Median over ``rounds`` of the mean time of ``n`` back-to-back calls (ns)."""
    fn()
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        out.append((time.perf_counter_ns() - t0) / n)
    return float(np.median(out))


def stages(A, B, oa, ob, poses, n=10000):
    """Where the time of one ``collide(..., contacts="first")`` goes: the same call cut into stages,
    10k calls each, against fcl's bare call, per pose (printed)."""
    import fcl

    import importlib

    C = importlib.import_module("spacetrees.collide")  # the module (st.collide is the function)

    ep = C._entry_point("first_b")
    ba, bb = C._packed(A, "a")[1], C._packed(B, "b")[1]
    thin = st.Collider(A, B)
    import numba

    # the cheapest compiled call with the same arguments: the floor of any kernel called from Python
    floor = numba.njit(lambda a, b, p: a[0] + b[0] + p[0, 0]).compile(C._SIGS["first_b"])
    print(f"stages (ns per call, mean of {n}, median of 7; load {os.getloadavg()}):")
    print(f"  {'pose':22s} {'empty':>7s} {'floor':>7s} {'kernel':>7s} {'Collider':>8s} {'collide':>8s} {'fcl':>7s}")
    for name, c in poses.items():
        pose = np.eye(4)
        pose[:3, 3] = c
        ob.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        req, res = fcl.CollisionRequest, fcl.CollisionResult
        r = [_per_call_ns(lambda: None, n), _per_call_ns(lambda: floor(ba, bb, pose), n), _per_call_ns(lambda: ep(ba, bb, pose), n),
             _per_call_ns(lambda: thin(pose), n), _per_call_ns(lambda: st.collide(A, B, pose_b=pose), n),
             _per_call_ns(lambda: fcl.collide(oa, ob, req(), res()), n)]
        print(f"  {name:22s} " + " ".join(f"{x:7.0f}" for x in r), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small meshes, few poses")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--poses", type=int, default=10000)
    ap.add_argument("--volume", default="obb")
    ap.add_argument("--out", default="bench-results")
    ap.add_argument("--stages", action="store_true", help="only the per-stage cost of one first-contact call")
    args = ap.parse_args(argv)
    import fcl

    Tv, Tf = torus(nu=60, nv=30) if args.quick else torus()
    Sv, Sf = sphere(n=40) if args.quick else sphere(n=159)
    print(f"torus {len(Tf)} triangles, sphere {len(Sf)} triangles; load {os.getloadavg()}")
    t0 = time.perf_counter()
    A = st.build(st.Scene(Tv, Tf), "bvh", volume=args.volume, dtype="float64", max_leaf_size=4)
    B = st.build(st.Scene(Sv, Sf), "bvh", volume=args.volume, dtype="float64", max_leaf_size=4)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    ma, mb = fcl_model(Tv, Tf), fcl_model(Sv, Sf)
    t_fcl_build = time.perf_counter() - t0
    oa = fcl.CollisionObject(ma, fcl.Transform())
    ob = fcl.CollisionObject(mb, fcl.Transform())
    print(f"build: spacetrees {t_build:.2f} s (both), fcl {t_fcl_build:.2f} s (both)")
    import importlib

    C = importlib.import_module("spacetrees.collide")
    t0 = time.perf_counter()
    mb = [C._packed(T, "a")[1].nbytes / 1e6 for T in (A, B)]
    print(f"query buffers (packed once per tree, cached): {mb[0]:.1f} MB + {mb[1]:.1f} MB in "
          f"{time.perf_counter() - t0:.3f} s")
    from spacetrees import _config

    _config.set_threads(1)
    if args.stages:
        return stages(A, B, oa, ob, POSES)
    rows = []
    for name, c in POSES.items():
        pose = np.eye(4)
        pose[:3, 3] = c
        ob.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        # warm up (compile)
        st.collide(A, B, pose_b=pose)
        st.collide(A, B, pose_b=pose, contacts="all")
        st.distance(A, B, pose_b=pose)
        thin = st.Collider(A, B)  # the prepared pair: calling it with b's pose is the thin path
        thin(pose)

        def f_first():
            return fcl.collide(oa, ob, fcl.CollisionRequest(), fcl.CollisionResult())

        def f_first_set():  # as a planner calls it: set the pose from the 4x4, fresh request and result
            ob.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
            return fcl.collide(oa, ob, fcl.CollisionRequest(), fcl.CollisionResult())

        def f_all():
            res = fcl.CollisionResult()
            fcl.collide(oa, ob, fcl.CollisionRequest(num_max_contacts=10 ** 8, enable_contact=True), res)
            return res

        def f_dist():
            res = fcl.DistanceResult()
            fcl.distance(oa, ob, fcl.DistanceRequest(enable_nearest_points=True), res)
            return res

        rep_fast = max(args.repeats, 200)
        t = {k: [] for k in ("first", "collider", "fcl_first", "fcl_first_set", "all", "fcl_all", "dist", "fcl_dist")}
        for _ in range(args.repeats):  # alternate us and fcl
            t["first"].append(_median_time(lambda: st.collide(A, B, pose_b=pose), rep_fast))
            t["fcl_first"].append(_median_time(f_first, rep_fast))
            t["collider"].append(_median_time(lambda: thin(pose), rep_fast))
            t["fcl_first_set"].append(_median_time(f_first_set, rep_fast))
            t["all"].append(_median_time(lambda: st.collide(A, B, pose_b=pose, contacts="all"), 3))
            t["fcl_all"].append(_median_time(f_all, 3))
            t["dist"].append(_median_time(lambda: st.distance(A, B, pose_b=pose), 3))
            t["fcl_dist"].append(_median_time(f_dist, 3))
        t = {k: float(np.median(v)) for k, v in t.items()}
        ours_first = st.collide(A, B, pose_b=pose)
        ours_all = st.collide(A, B, pose_b=pose, contacts="all").pairs
        fcl_hit = f_first() > 0
        fres = f_all()
        fcl_pairs = {(cc.b1, cc.b2) for cc in fres.contacts}
        t0 = time.perf_counter()
        brute = brute_collide(A, B, pose_b=pose)
        t_brute = time.perf_counter() - t0
        same_brute = ours_all.shape == brute.shape and bool(np.all(ours_all == brute))
        ours_set = set(map(tuple, ours_all.tolist()))
        d = st.distance(A, B, pose_b=pose)
        fd = f_dist()
        t0 = time.perf_counter()
        true_gap = brute_distance(A, B, pose_b=pose, cutoff=d.distance + 1e-6) if d.distance > 0 else 0.0
        t_bd = time.perf_counter() - t0
        row = {"pose": name, "hit": bool(ours_first.hit), "fcl_hit": bool(fcl_hit), "pairs": int(len(ours_all)),
               "brute_pairs": int(len(brute)), "pairs_equal_brute": same_brute, "fcl_pairs": len(fcl_pairs),
               "pairs_equal_fcl": ours_set == fcl_pairs, "distance": d.distance, "true_gap": true_gap,
               "fcl_distance": float(fd.min_distance), "distance_error": abs(d.distance - true_gap),
               "brute_seconds": t_brute + t_bd, **{f"t_{k}": v for k, v in t.items()}}
        row["ratio_first"] = t["first"] / t["fcl_first"]
        row["ratio_first_set"] = t["first"] / t["fcl_first_set"]
        row["ratio_collider"] = t["collider"] / t["fcl_first"]
        assert thin(pose).hit == ours_first.hit
        row["ratio_all"] = t["all"] / t["fcl_all"]
        row["ratio_dist"] = t["dist"] / t["fcl_dist"]
        rows.append(row)
        print(f"{name:22s} hit {row['hit']}/{row['fcl_hit']} first {t['first']*1e6:8.1f} us vs fcl "
              f"{t['fcl_first']*1e6:8.1f} ({t['fcl_first_set']*1e6:.1f} with setTransform) = {row['ratio_first']:.2f}x"
              f" ({row['ratio_first_set']:.2f}x); Collider {t['collider']*1e6:.1f} us = {row['ratio_collider']:.2f}x | all {len(ours_all)} pairs (brute {len(brute)}, equal {same_brute}; "
              f"fcl {len(fcl_pairs)}) {t['all']*1e3:.2f} ms vs {t['fcl_all']*1e3:.2f} = {row['ratio_all']:.2f}x | "
              f"dist {d.distance:.12f} (true {true_gap:.12f}, fcl {fd.min_distance:.12f}) {t['dist']*1e3:.3f} ms vs "
              f"{t['fcl_dist']*1e3:.3f} = {row['ratio_dist']:.2f}x", flush=True)
    # batched poses near the torus
    rng = np.random.default_rng(1)
    n = 300 if args.quick else args.poses
    from scipy.spatial.transform import Rotation

    Rm = Rotation.random(n, random_state=2).as_matrix()
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = rng.uniform(0.6, 2.0, n)
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, :3, :3] = Rm
    P[:, :3, 3] = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-0.6, 0.6, n)], -1)
    st.collide_many(A, B, P[:10], threads=2)

    def fcl_loop():
        out = np.empty(n, bool)
        for k in range(n):
            ob.setTransform(fcl.Transform(P[k, :3, :3], P[k, :3, 3]))
            out[k] = fcl.collide(oa, ob, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
        return out

    tm, tf = [], []
    for _ in range(max(3, args.repeats // 2)):
        t0 = time.perf_counter()
        ours = st.collide_many(A, B, P, threads=2)
        tm.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theirs = fcl_loop()
        tf.append(time.perf_counter() - t0)
    same = bool(np.all(ours == theirs))
    t1 = []
    for _ in range(3):
        t0 = time.perf_counter()
        st.collide_many(A, B, P, threads=1)
        t1.append(time.perf_counter() - t0)
    many = {"poses": n, "hits": int(ours.sum()), "same_as_fcl": same, "disagree": int((ours != theirs).sum()),
            "poses_per_s_2threads": n / float(np.median(tm)), "poses_per_s_1thread": n / float(np.median(t1)),
            "fcl_poses_per_s": n / float(np.median(tf))}
    many["speedup"] = many["poses_per_s_2threads"] / many["fcl_poses_per_s"]
    print(f"collide_many {n} poses: {many['poses_per_s_2threads']:.0f}/s (2 threads), "
          f"{many['poses_per_s_1thread']:.0f}/s (1 thread) vs fcl loop {many['fcl_poses_per_s']:.0f}/s (1 thread): "
          f"{many['speedup']:.2f}x; {many['hits']} hits, same answers: {same} ({many['disagree']} differ)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"machine": platform.processor() or platform.machine(), "load": os.getloadavg(), "volume": args.volume,
              "torus_triangles": int(len(Tf)), "sphere_triangles": int(len(Sf)), "poses": rows, "collide_many": many,
              "build_seconds": t_build, "fcl_build_seconds": t_fcl_build}
    (out / "collide.json").write_text(json.dumps(report, indent=1))
    print(f"load {os.getloadavg()}; wrote {out / 'collide.json'}")


if __name__ == "__main__":
    main()
