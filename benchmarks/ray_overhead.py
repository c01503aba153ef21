"""The fixed per-ray cost of a ray query (issue 16): end-to-end ns/ray of ``intersect`` / ``occluded``.

Ray sets on one scene (default: the stadium demo scene):

* ``miss``: ``n`` rays that miss the root box (``O = 1e4``, ``D = +x``): what every ray pays before its
  first box test and after its last (validation, copies, set-up, outputs, packaging);
* ``camera``, ``random``, ``shadow``: the bench's ray sets (:mod:`spacetrees.bench.rays`; shadow rays
  with a per-ray ``tmax = 1``, any hit).

Each set is given as float32 (the bench's rays) and as float64 arrays, and traced with 1 and
``--threads`` Numba threads; the figure is the minimum over ``--rounds`` rounds (the contenders of a
round alternate), in wall time and in the process's CPU time (all threads: on a loaded machine the
one-thread CPU time is the steadier figure). ``--json FILE`` writes ``{structure: {set/dtype/threads:
[wall ns, cpu ns]}}``; run the script in two
checkouts (``PYTHONPATH``) alternately to compare them.

    python benchmarks/ray_overhead.py --structures bvh,kdtree,grid,octree --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import spacetrees as st
from spacetrees.bench import rays as bench_rays


def ray_sets(scene, size, n, accel):
    """``{name: (O, D, tmax or None)}`` as float32 arrays (``None``: a closest-hit query)."""
    O = np.full((n, 3), 1e4, np.float32)
    D = np.zeros((n, 3), np.float32)
    D[:, 0] = 1.0
    cam = bench_rays.camera_rays(scene, size, size)
    rnd = bench_rays.random_rays(scene, n, seed=1)
    h = accel.intersect(cam[0].astype(np.float64), cam[1].astype(np.float64))
    shadow = bench_rays.shadow_rays(scene, cam[0], cam[1], h.t, h.prim)
    return {"miss": (O, D, None), "camera": (*cam, None), "random": (*rnd, None),
            "shadow": (*shadow, np.ones(len(shadow[0]), np.float32))}


def _time(accel, O, D, tmax, threads):
    """Wall and process CPU seconds of one query."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    if tmax is None:
        accel.intersect(O, D, threads=threads)
    else:
        accel.occluded(O, D, tmax=tmax, threads=threads)
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="stadium")
    p.add_argument("--structures", default="bvh")
    p.add_argument("--sets", default="miss,camera,random,shadow")
    p.add_argument("--size", type=int, default=1024, help="camera is size x size")
    p.add_argument("--rays", type=int, default=1_000_000, help="miss and random rays")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--dtypes", default="float32,float64")
    p.add_argument("--json")
    a = p.parse_args(argv)
    scene = st.demo_scene(a.scene)
    print(f"spacetrees from {os.path.dirname(st.__file__)}; load average {os.getloadavg()}")
    out = {}
    for name in a.structures.split(","):
        accel = st.build(scene, name)
        sets = ray_sets(scene, a.size, a.rays, accel)
        cases = []
        for set_name in a.sets.split(","):
            O32, D32, tmax32 = sets[set_name]
            for dt in a.dtypes.split(","):
                O, D = O32.astype(dt), D32.astype(dt)
                tmax = None if tmax32 is None else tmax32.astype(dt)
                for threads in sorted({1, a.threads}):
                    cases.append((f"{set_name}/{dt}/{threads}", O, D, tmax, threads))
        for _, O, D, tmax, threads in cases:  # warm-up (compilation, first page faults)
            _time(accel, O[:4096], D[:4096], None if tmax is None else tmax[:4096], threads)
        best = {c[0]: [np.inf, np.inf] for c in cases}
        for _ in range(a.rounds):
            for key, O, D, tmax, threads in cases:
                wall, cpu = _time(accel, O, D, tmax, threads)
                best[key] = [min(best[key][0], wall * 1e9 / len(O)), min(best[key][1], cpu * 1e9 / len(O))]
        out[name] = best
        print(f"{name}: ns/ray, min of {a.rounds} rounds: wall, process CPU (all threads)")
        for key, (ns, cpu) in best.items():
            print(f"  {key:24s} {ns:8.1f} {cpu:8.1f}")
    print(f"load average {os.getloadavg()}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
