"""Measuring the peers (:mod:`spacetrees.bench.peers`) on the bench's ray sets: Embree in one thread and in
several processes, Open3D with ``threads``; their answers become the reference for agreement."""

from __future__ import annotations

import numpy as np

from .measure import agree, median, rate, ray_entry, repeat_builds, row, set_build, timed
from .peers import embree_multiprocess


def measure_embree(emb, tris32, sets, repeats, threads, ref):
    """Embree's row: build seconds, and closest hits of ``sets`` in one thread (and in ``threads`` Python threads).

    Parameters
    ----------
    emb : Embree
        An available adapter.
    tris32 : (m, 3, 3) float32
    sets : dict
        ``set name -> (O, D, None)`` (closest-hit sets only).
    repeats, threads : int
    ref : dict
        Receives ``ref["embree"][set name] = (t, prim)``.

    Returns
    -------
    dict
        The row (scene not set).
    """
    out = row(None, len(tris32), "embree", "peer", "ok", 1)
    out["version"] = emb.version
    set_build(out, repeat_builds(lambda: emb.build(tris32), repeats), "Embree's own TBB pool (all cores)")
    ref["embree"] = {}
    for name, (O, D, _) in sets.items():
        emb.closest(O[:256], D[:256])
        (t, prim), secs = timed(lambda: emb.closest(O, D), repeats)
        e = ray_entry("closest", len(O), secs)
        e["mrays_per_s_1thread"] = e["mrays_per_s"]
        e["hit_fraction"] = float(np.mean(prim >= 0))
        if threads > 1:
            py = [emb.closest_threads(O, D, threads) for _ in range(repeats)]
            e["mrays_per_s_python_threads"] = rate(len(O), median(py))
            e["python_threads"] = threads
        e["basis"] = "1 thread"
        out["rays"][name] = e
        ref["embree"][name] = (t, prim)
    return out


def measure_embree_shadow(emb, row, shadow, repeats, ref):
    """Add the shadow set ``(O, D, T)`` (occlusion, one thread) to Embree's ``row`` and to ``ref``."""
    O, D, T = shadow
    emb.occluded(O[:256], D[:256], T[:256])
    occ, secs = timed(lambda: emb.occluded(O, D, T), repeats)
    e = ray_entry("occluded", len(O), secs)
    e["mrays_per_s_1thread"] = e["mrays_per_s"]
    e["hit_fraction"] = float(np.mean(occ))
    e["basis"] = "1 thread"
    row["rays"]["shadow"] = e
    ref["embree"]["shadow"] = occ


def measure_embree_processes(row, tris32, sets, threads, repeats):
    """Embree in ``threads`` processes (:func:`~spacetrees.bench.peers.embree_multiprocess`) on every set.

    Where that beats one thread it becomes the entry's ``mrays_per_s`` (``basis`` says which);
    a failure is recorded as ``row["processes_error"]``.
    """
    try:
        walls = embree_multiprocess(tris32, dict(sets), threads, repeats)
    except Exception as exc:
        row["processes_error"] = f"{type(exc).__name__}: {exc}"
        return
    for name, secs in walls.items():
        e = row["rays"].get(name)
        if e is None:
            continue
        e["mrays_per_s_processes"] = rate(e["n"], median(secs))
        e["seconds_processes_all"] = secs
        e["processes"] = threads
        # Embree's best with at most `threads` cores: the multi-process figure unless one thread was faster
        # (tiny ray sets, where starting the processes together costs more than the work)
        if e["mrays_per_s_processes"] > e["mrays_per_s_1thread"]:
            e["mrays_per_s"] = e["mrays_per_s_processes"]
            e["seconds"] = median(secs)
            e["basis"] = f"{threads} processes"
    row["threads"] = threads


def measure_open3d(o3d_peer, scene, sets, repeats, threads):
    """Open3D's row: build seconds and every set (closest hits, or occlusion where ``T`` is given) with ``threads``.

    Returns
    -------
    row : dict
        The row (scene not set).
    answers : dict
        ``set name -> (t, prim) or occluded``, for :func:`agree_row`.
    """
    out = row(None, scene.n_triangles, "open3d", "peer", "ok", threads)
    out["version"] = o3d_peer.version
    v32, f = scene.vertices.astype(np.float32), scene.faces
    set_build(out, repeat_builds(lambda: o3d_peer.build(v32, f, threads), repeats), threads)
    answers = {}
    for name, (O, D, T) in sets.items():
        R = o3d_peer.rays(O, D)
        if T is None:
            o3d_peer.closest(o3d_peer.rays(O[:256], D[:256]))
            (t, prim), secs = timed(lambda: o3d_peer.closest(R), repeats)
            e = ray_entry("closest", len(O), secs)
            e["hit_fraction"] = float(np.mean(prim >= 0))
            answers[name] = (t, prim)
        else:
            o3d_peer.occluded(o3d_peer.rays(O[:256], D[:256]), 1.0)
            occ, secs = timed(lambda: o3d_peer.occluded(R, 1.0), repeats)
            e = ray_entry("occluded", len(O), secs)
            e["hit_fraction"] = float(np.mean(occ))
            answers[name] = occ
        out["rays"][name] = e
    return out, answers


def agree_row(row, answers, ref, ref_name):
    """Add the agreement of a peer's ``answers`` with the reference ``ref[ref_name]`` to its ``row``."""
    for name, mine in answers.items():
        theirs = ref[ref_name].get(name)
        if theirs is not None:
            row["rays"][name]["agreement"] = agree(mine, theirs, ref_name)
