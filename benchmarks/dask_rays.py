"""Dask benchmark: random rays on the stadium through a LocalCluster against a local ``intersect``.

Usage::

    python benchmarks/dask_rays.py [--rays 16000000] [--chunk 1000000] [--workers 2] [--repeats 5]
                                   [--kill] [--render 4096] [--out results.json]

* rays: ``--rays`` random rays (``spacetrees.bench.rays.random_rays``, float32, one seed per chunk of
  ``--chunk`` rays) on ``spacetrees.demo.stadium()`` with the BVH. The local run is
  ``accel.intersect(O, D, threads=W*T)`` on the rays in memory; the Dask run is the same query on
  the same rays as a Dask array persisted on a ``LocalCluster`` of ``--workers`` processes of
  ``--threads`` threads, timed to the hits persisted on the workers (``persist`` + ``wait``), and
  separately to all hits gathered on the client (``dask.compute``). Local and Dask runs alternate,
  ``--repeats`` of each after an untimed warm-up of each; medians are printed with their ratio, the
  structure copies each worker received, and whether every field of the hits equals the local ones.
* ``--kill``: one more Dask run in which one worker's process is killed (SIGKILL) part way through;
  its nanny restarts it, Dask re-runs its lost chunks, and the gathered hits are compared with the
  local ones.
* ``--render N``: an NxN render of the stadium in bands on the cluster against the local render,
  compared pixel for pixel (both timed once).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import threading
import time
from types import SimpleNamespace

import numpy as np

import spacetrees as st
from spacetrees import _dask
from spacetrees.bench.rays import random_rays
from spacetrees.demo import stadium


def _chunk_rays(scene, n, seed):
    return random_rays(scene, n, seed)


def _load():
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main(argv=None):
    import dask
    import dask.array as da
    from distributed import Client, LocalCluster, wait

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=16_000_000)
    ap.add_argument("--chunk", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--kill", action="store_true")
    ap.add_argument("--render", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    scene = stadium()
    accel = st.build(scene, "bvh")
    sizes = [min(args.chunk, args.rays - a) for a in range(0, args.rays, args.chunk)]
    parts = [_chunk_rays(scene, n, seed) for seed, n in enumerate(sizes)]
    O = np.concatenate([p[0] for p in parts])
    D = np.concatenate([p[1] for p in parts])
    del parts
    local_threads = args.workers * args.threads
    out = {"rays": args.rays, "chunk": args.chunk, "workers": args.workers, "threads_per_worker": args.threads,
           "local_threads": local_threads, "load_before": _load()}
    print(f"stadium: {scene.n_triangles} triangles, bvh built in {accel.build_seconds:.2f} s; {args.rays} rays in "
          f"{len(sizes)} chunks; local {local_threads} threads; {out['load_before']}")

    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=args.threads, processes=True,
                           dashboard_address=":0")
    client = Client(cluster)
    print(f"dask: {_dask.describe(client)}")
    try:
        box = SimpleNamespace(bounds=scene.bounds)  # all the generator needs (not the 200k triangles)
        gen = [dask.delayed(_chunk_rays, pure=True)(box, n, seed) for seed, n in enumerate(sizes)]
        Od = da.concatenate([da.from_delayed(g[0], (n, 3), np.float32) for g, n in zip(gen, sizes)])
        Dd = da.concatenate([da.from_delayed(g[1], (n, 3), np.float32) for g, n in zip(gen, sizes)])
        Od, Dd = client.persist([Od, Dd])
        wait([Od, Dd])

        def local():
            t0 = time.perf_counter()
            hits = accel.intersect(O, D, threads=local_threads)
            return time.perf_counter() - t0, hits

        def dask_persist():
            t0 = time.perf_counter()
            fields = client.persist(list(accel.intersect(Od, Dd)))
            wait(fields)
            dt = time.perf_counter() - t0
            del fields
            return dt

        def dask_gather():
            t0 = time.perf_counter()
            got = dask.compute(*accel.intersect(Od, Dd))
            return time.perf_counter() - t0, got

        _, ref = local()  # warm-up (compiles or loads the kernels)
        dask_persist()
        t_local, t_dask, t_gather = [], [], []
        for _ in range(args.repeats):
            t_local.append(local()[0])
            t_dask.append(dask_persist())
            dt, got = dask_gather()
            t_gather.append(dt)
        same = all(np.array_equal(a, b) for a, b in zip(got, ref))
        del got
        ml, md, mg = (statistics.median(x) for x in (t_local, t_dask, t_gather))
        out.update({
            "local_s": t_local, "dask_persist_s": t_dask, "dask_gather_s": t_gather,
            "local_Mrays_s": args.rays / ml / 1e6, "dask_Mrays_s": args.rays / md / 1e6,
            "dask_gather_Mrays_s": args.rays / mg / 1e6, "ratio": ml / md, "ratio_gather": ml / mg,
            "identical": same, "transfers": _dask.transfers(accel, client), "load_after": _load(),
        })
        print(f"local ({local_threads} threads): median {ml:.3f} s = {out['local_Mrays_s']:.2f} Mrays/s  {np.round(t_local, 3).tolist()}")
        print(f"dask, persisted on workers: median {md:.3f} s = {out['dask_Mrays_s']:.2f} Mrays/s  ({ml / md:.2f}x local)  {np.round(t_dask, 3).tolist()}")
        print(f"dask, gathered to client:  median {mg:.3f} s = {out['dask_gather_Mrays_s']:.2f} Mrays/s  ({ml / mg:.2f}x local)  {np.round(t_gather, 3).tolist()}")
        print(f"hits identical to local: {same}; structure copies per worker: {out['transfers']}; {out['load_after']}")

        if args.kill:
            pids = client.run(os.getpid)
            victim = sorted(pids)[0]
            delay = 0.4 * md

            def kill():
                os.kill(pids[victim], signal.SIGKILL)

            timer = threading.Timer(delay, kill)
            t0 = time.perf_counter()
            timer.start()
            got = dask.compute(*accel.intersect(Od, Dd))
            dt = time.perf_counter() - t0
            timer.join()
            same_k = all(np.array_equal(a, b) for a, b in zip(got, ref))
            del got
            client.wait_for_workers(args.workers, timeout=120)
            out.update({"kill_after_s": delay, "kill_run_s": dt, "kill_identical": same_k,
                        "transfers_after_kill": _dask.transfers(accel, client)})
            print(f"killed worker {victim} (pid {pids[victim]}) {delay:.2f} s into the job: finished in {dt:.2f} s, "
                  f"hits identical and complete: {same_k}; copies per worker now {out['transfers_after_kill']}")
        del ref

        if args.render:
            cam = st.Camera.default_for(scene, args.render, args.render)
            t0 = time.perf_counter()
            img_local, _ = st.render(accel, cam, threads=local_threads)
            tl = time.perf_counter() - t0
            t0 = time.perf_counter()
            img_dask, rs = st.render(accel, cam, client=client)
            tr = time.perf_counter() - t0
            diff = int(np.any(img_local != img_dask, axis=-1).sum())
            out.update({"render": args.render, "render_local_s": tl, "render_dask_s": tr, "render_tiles": rs["tiles"],
                        "render_pixels_differing": diff})
            print(f"render {args.render}x{args.render}: local {tl:.1f} s, dask {tr:.1f} s in {rs['tiles']} tiles; "
                  f"pixels differing: {diff}")
    finally:
        client.close()
        cluster.close()
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2, default=str)
    return out


if __name__ == "__main__":
    main()
