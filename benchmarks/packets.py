"""Ray packets (issue 16): Embree vs the scalar BVH walk vs the one-ray SIMD walk vs packets.

For each scene (default: the bench's 1.3M-triangle ``sphere``, ``stadium`` and the bunny from
``SPACETREES_MESHES``), three ray sets as the bench makes them (:mod:`spacetrees.bench.rays`): a
``size x size`` pinhole camera (closest hit), ``random`` random rays (closest hit) and shadow rays from
the camera hits towards a point light (any hit, ``tmax = 1``). Contenders, alternated within every
repeat (median of ``--repeats``), first with 1 thread, then with ``--threads``:

* ``embree``: embreex ``run`` (``rtcIntersect1``/``rtcOccluded1`` per ray; with several threads, Python
  threads over shares of the rays, as the bench does: embreex holds the GIL, so this is not Embree's
  real multi-core rate);
* ``scalar``: ``build(scene, "bvh")`` (float32 tree, float64 walk);
* ``simd1``: ``kernel="simd"`` with packets off (``packet_policy="off"``: the one-ray SIMD walk);
* ``packet``: ``kernel="simd"`` as shipped (``packet_policy="auto"``: the per-packet choice).

Prints ns/ray, the ratios, which path the packet kernel took for each ray set, and whether every
closest hit ``(t, prim)`` and any-hit flag equals the scalar walk's. ``--json FILE`` writes the numbers.

    python benchmarks/packets.py --scenes sphere,stadium,bunny --size 1024 --random 1000000 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import spacetrees as st
from spacetrees.bench import peers
from spacetrees.bench import rays as bench_rays
from spacetrees.bench.peers import _python_threads


def _load(name):
    if name == "bunny":
        folder = os.environ.get("SPACETREES_MESHES", "/work/shared/meshes")
        return st.load(os.path.join(folder, "bunny.obj"))
    spec, *params = name.split(":")
    kwargs = {k: int(v) for k, v in (p.split("=") for p in params)}
    return st.demo_scene(spec, **kwargs)


def _ours(accel, kernel, policy, O, D, tmax, threads):
    accel.options["kernel"] = kernel
    accel.packet_policy = policy
    t0 = time.perf_counter()
    if tmax is None:
        r = accel.intersect(O, D, threads=threads)
    else:
        r = accel.occluded(O, D, tmax=tmax, threads=threads)
    return time.perf_counter() - t0, r


def _embree(e, O32, D32, tmax32, threads):
    t0 = time.perf_counter()
    if threads == 1:
        e.closest(O32, D32) if tmax32 is None else e.occluded(O32, D32, tmax32)
        return time.perf_counter() - t0
    if tmax32 is None:
        return _python_threads(lambda a, b: e.scene.run(O32[a:b], D32[a:b], output=1), len(O32), threads)
    return _python_threads(lambda a, b: e.occluded(O32[a:b], D32[a:b], tmax32[a:b]), len(O32), threads)


def run_scene(name, size, n_random, repeats, threads):
    scene = _load(name)
    t0 = time.perf_counter()
    accel = st.build(scene, "bvh", kernel="simd")
    build_s = time.perf_counter() - t0
    e = peers.peer("embree")
    e.build(scene.vertices[scene.faces].astype(np.float32))
    cam = bench_rays.camera_rays(scene, size, size)
    rnd = bench_rays.random_rays(scene, n_random, seed=1)
    accel.options["kernel"] = "scalar"
    h = accel.intersect(cam[0].astype(np.float64), cam[1].astype(np.float64))
    shadow = bench_rays.shadow_rays(scene, cam[0], cam[1], h.t, h.prim)
    sets = {"camera": (*cam, None), "random": (*rnd, None), "shadow": (*shadow, np.ones(len(shadow[0]), np.float32))}
    out = {"scene": name, "triangles": int(scene.n_triangles), "build_s": build_s, "sets": {}}
    for label, (O32, D32, tmax32) in sets.items():
        O = O32.astype(np.float64)
        D = D32.astype(np.float64)
        tmax = None if tmax32 is None else tmax32.astype(np.float64)
        # correctness and the path taken (also compiles/warms every contender)
        _, ref = _ours(accel, "scalar", "auto", O, D, tmax, None)
        same = {}
        paths = {}
        for k, pol in (("simd1", "off"), ("packet", "auto")):
            _, r = _ours(accel, "simd", pol, O, D, tmax, None)
            paths[k] = dict(accel.last_paths)
            if tmax is None:
                same[k] = bool(np.array_equal(r.t, ref.t) and np.array_equal(r.prim, ref.prim)
                               and np.array_equal(r.u, ref.u) and np.array_equal(r.v, ref.v))
            else:
                same[k] = bool(np.array_equal(r, ref))
        _embree(e, O32, D32, tmax32, 1)
        res = {}
        for th in (1, threads):
            times = {k: [] for k in ("embree", "scalar", "simd1", "packet")}
            for rep in range(repeats):
                times["embree"].append(_embree(e, O32, D32, tmax32, th))
                times["scalar"].append(_ours(accel, "scalar", "auto", O, D, tmax, th)[0])
                times["simd1"].append(_ours(accel, "simd", "off", O, D, tmax, th)[0])
                times["packet"].append(_ours(accel, "simd", "auto", O, D, tmax, th)[0])
            res[th] = {k: float(np.median(v)) / len(O) * 1e9 for k, v in times.items()}
        out["sets"][label] = {"rays": len(O), "ns_per_ray": res, "paths": paths["packet"], "same_as_scalar": same}
        r1, rt = res[1], res[threads]
        print(f"{name} {label} ({len(O)} rays): paths {paths['packet']}, same as scalar {same}", flush=True)
        for th, r in ((1, r1), (threads, rt)):
            print(f"  {th} thread(s) ns/ray: embree {r['embree']:.0f}  scalar {r['scalar']:.0f}  simd1 {r['simd1']:.0f}"
                  f"  packet {r['packet']:.0f} | packet vs embree {r['embree'] / r['packet']:.2f}x, vs scalar"
                  f" {r['scalar'] / r['packet']:.2f}x, vs simd1 {r['simd1'] / r['packet']:.2f}x", flush=True)
    accel.options["kernel"] = "simd"
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="sphere,stadium,bunny")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--random", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    print(f"load average {os.getloadavg()}", flush=True)
    results = [run_scene(s, a.size, a.random, a.repeats, a.threads) for s in a.scenes.split(",")]
    print(f"load average {os.getloadavg()}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
