"""A bench run: its configuration (:func:`make_config`) and :func:`run`, which loads the scenes, makes the
ray sets, measures the peers and every structure on each scene and fits the cost model."""

from __future__ import annotations

import datetime
import gc
import traceback

import numpy as np

from . import peers as peer_mod
from .machine import machine_info
from .measure import effective_threads, numba_threads, ratios, row, status_line
from .measure_peers import (agree_row, measure_embree, measure_embree_processes, measure_embree_shadow,
                            measure_open3d)
from .measure_structures import first_calls, measure_structure, size_limits, structure_names
from .model import apply_cost_model
from .rays import camera_rays, random_rays, shadow_rays
from .report import write_partial
from .progress import Progress
from .scenes import DEFAULT_SCENES, default_meshes_dir, resolve_scenes


def make_config(**overrides):
    """The benchmark configuration (a dict) with the defaults of ``spacetrees bench``.

    Parameters
    ----------
    **overrides
        Any of the keys: ``scenes`` (specs, see :func:`~spacetrees.bench.resolve_scenes`),
        ``structures`` (None: all but ``brute``), ``peers``, ``threads``, ``repeats``, ``camera``
        (width, height), ``random_rays``, ``stats_rays``, ``shadows``, ``seed``, ``meshes`` (folder),
        ``out`` (folder), ``max_build_seconds``, ``max_query_seconds``, ``max_triangles``
        (structure -> triangles), ``embree_processes``, ``plot``, ``progress``, ``quick``.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        For an unknown key.
    """
    config = {
        "scenes": list(DEFAULT_SCENES), "structures": None, "peers": list(peer_mod.PEERS), "threads": 2,
        "repeats": 3, "camera": (1024, 1024), "random_rays": 1_000_000, "stats_rays": 65536,
        "shadows": True, "seed": 0, "meshes": default_meshes_dir(), "out": "bench-results",
        "max_build_seconds": 120.0, "max_query_seconds": 60.0, "max_triangles": {},
        "embree_processes": True, "plot": True, "progress": True, "quick": False,
    }
    unknown = set(overrides) - set(config)
    if unknown:
        raise ValueError(f"unknown bench option(s): {', '.join(sorted(unknown))}")
    config.update(overrides)
    return config


def run(config):
    """Run the benchmark described by ``config``.

    Parameters
    ----------
    config : dict
        Of :func:`make_config`.

    Returns
    -------
    dict
        ``created``, ``config``, ``machine``, ``first_call`` (per structure), ``scenes``, ``rows`` (one
        per scene and structure or peer), ``cost_model`` and ``notes``.
    """
    from ..accel import build

    threads = effective_threads(int(config["threads"]))
    repeats = max(1, int(config["repeats"]))
    names = structure_names(config["structures"])
    scene_specs, notes = resolve_scenes(config["scenes"], config["meshes"])
    limits = size_limits(names, config["max_triangles"])

    progress = Progress(config["progress"], total=len(names) + len(scene_specs) * (1 + len(names)))
    # ---- load the scenes (smallest first, so that a structure too slow to build on one is skipped on larger ones)
    scenes = []
    for label, family, loader, source in scene_specs:
        progress.say(f"loading {label}")
        scenes.append((label, family, loader(), source))
    scenes.sort(key=lambda s: s[2].n_triangles)

    # ---- peers
    peer_objs = {}
    for p in config["peers"]:
        obj = peer_mod.peer(p)
        peer_objs[p] = obj
        if not obj.available:
            notes.append(f"{p} unavailable: {obj.reason}")

    # ---- first calls (Numba compilation or cache loading), once per structure, on a tiny scene
    first_call = first_calls(names, threads, progress)

    rows, scene_rows = [], []
    slow_build = {}  # structure -> (triangles, seconds, scene) of a build over the limit
    for label, family, scene, source in scenes:
        m = scene.n_triangles
        progress.say(f"{label}: rays and peers")
        Oc, Dc = camera_rays(scene, *config["camera"])
        Oi, Di = random_rays(scene, int(config["random_rays"]), int(config["seed"]))
        sets = {"coherent": (Oc, Dc, None), "incoherent": (Oi, Di, None)}
        srow = {"scene": label, "family": family, "source": source, "triangles": int(m),
                "bounds": scene.bounds.tolist(), "rays": {}}
        tris32 = np.ascontiguousarray(scene.triangles.astype(np.float32))

        # references for shadow rays: Embree's camera hits when available, else a BVH's
        ref = {}
        emb = peer_objs.get("embree")
        peer_rows = {}
        if emb is not None and emb.available:
            peer_rows["embree"] = measure_embree(emb, tris32, sets, repeats, threads, ref)
        if config["shadows"]:
            if "embree" in ref:
                t, prim = ref["embree"]["coherent"]
                srow["shadow_rays_from"] = "embree"
            else:
                with numba_threads(threads):
                    bvh = build(scene, "bvh")
                h = bvh.intersect(Oc.astype(np.float64), Dc.astype(np.float64), threads=threads)
                t, prim = h.t, h.prim
                srow["shadow_rays_from"] = "bvh"
                del bvh, h
            Os, Ds = shadow_rays(scene, Oc, Dc, t, prim)
            sets["shadow"] = (Os, Ds, np.ones(len(Os), np.float32))
            if "embree" in peer_rows:
                measure_embree_shadow(emb, peer_rows["embree"], sets["shadow"], repeats, ref)
        if "embree" in peer_rows and config["embree_processes"] and threads > 1:
            progress.say(f"{label}: embree x{threads} processes")
            measure_embree_processes(peer_rows["embree"], tris32, sets, threads, repeats)
        ref_name = "embree" if "embree" in ref else None
        for name in peer_mod.PEERS:
            if name not in peer_objs:
                continue
            obj = peer_objs[name]
            if not obj.available:
                peer_rows[name] = row(label, m, name, "peer", f"unavailable: {obj.reason}", threads)
            elif name == "open3d":
                peer_rows[name], answers = measure_open3d(obj, scene, sets, repeats, threads)
                if ref_name:
                    agree_row(peer_rows[name], answers, ref, ref_name)
        srow["rays"] = {k: int(len(v[0])) for k, v in sets.items()}
        scene_rows.append(srow)
        for r in peer_rows.values():
            r["scene"] = label
        rows.extend(peer_rows[k] for k in peer_mod.PEERS if k in peer_rows)
        progress.step(f"{label}: peers done")

        for name in names:
            progress.say(f"{label}: {name}")
            r = row(label, m, name, "spacetrees", "ok", threads)
            if name in limits and m > limits[name]:
                r["status"] = f"skipped ({m} triangles > limit {limits[name]} for {name})"
            elif name in slow_build and m >= slow_build[name][0]:
                tb, sec, where = slow_build[name]
                r["status"] = (f"skipped (build took {sec:.0f} s on {where} ({tb} triangles) > "
                               f"--max-build-seconds {config['max_build_seconds']:g})")
            elif "error" in first_call.get(name, {}):
                r["status"] = f"error: {first_call[name]['error']}"
            else:
                try:
                    measure_structure(r, name, scene, sets, repeats, threads, config, ref, ref_name,
                                      lambda text, label=label, name=name: progress.say(f"{label}: {name} {text}"))
                except Exception as exc:
                    r["status"] = f"error: {type(exc).__name__}: {exc}"
                    traceback.print_exc()
                if r["build_seconds"] is not None and r["build_seconds"] > config["max_build_seconds"]:
                    slow_build[name] = (m, r["build_seconds"], label)
            ratios(r, peer_rows)
            rows.append(r)
            gc.collect()
            progress.step(f"{label}: {name} {status_line(r)}")
        del sets, ref, tris32
        gc.collect()
        if config.get("out"):  # partial results, in case a long run is interrupted
            write_partial(config["out"], {"scenes": scene_rows, "rows": rows, "first_call": first_call})
    progress.close()

    model = apply_cost_model(rows)
    return {
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "config": _jsonable_config(config, threads, repeats),
        "machine": machine_info(threads),
        "first_call": first_call,
        "scenes": scene_rows,
        "rows": rows,
        "cost_model": model,
        "notes": notes + _standard_notes(config, threads),
    }


def _standard_notes(config, threads):
    notes = [
        f"spacetrees structures run their queries with {threads} Numba threads (numba.set_num_threads via threads=); "
        "builds run with the same setting (the BVH builder is serial).",
        "Mrays/s is the public API (intersect/occluded: ray validation and result packaging included); "
        "'kernel' Mrays/s is the traversal kernel alone on pre-validated rays.",
        "embreex's EmbreeScene.run holds the GIL (2 Python threads give no speed-up): Embree's multi-core figure "
        f"is {threads} processes, each with its own scene and an equal share of the rays, started together; "
        "ratios against Embree use that figure (its 1-thread figure is in the JSON). Embree builds with its own "
        "TBB pool on all cores.",
        "Open3D RaycastingScene runs with nthreads=threads for build and queries.",
        "All rays are rounded to float32 and given identically to every structure and peer; structures store "
        "float32 triangles (dtype='float32').",
    ]
    if not config["embree_processes"] or threads == 1:
        notes[2] = "Embree runs in 1 thread (embreex holds the GIL; --no-embree-processes): ratios use that figure."
    return notes


def _jsonable_config(config, threads, repeats):
    c = dict(config)
    c["camera"] = list(config["camera"])
    c["threads"] = threads
    c["repeats"] = repeats
    return c
