"""Traversal of the two-level structure: a top-level wide BVH over the instances' world boxes, and at
each instance the object's own BVH walked with the ray carried into object space.

A ray ``o + t d`` meets an instance with affine transform ``M`` where the object-space ray
``M^-1 o + t (M^-1 d)`` meets the object: the parameter ``t`` is the same in both spaces, so hit
distances, intervals and the closest-hit cut-off pass between the levels unchanged. Inside an object
the walk is the BVH's own (:func:`spacetrees.bvh._traverse._walk`, the watertight test of Woop,
Benthin and Wald 2013 on the object-space ray, so no ray slips between two triangles of one object).
The top level is ordered like the BVH's: child boxes sorted by entry distance, and a popped subtree
that starts beyond the closest hit found so far is skipped.

Layout (see :class:`spacetrees.instances.InstancesLayout`): the top rows have the BVH's row layout in
float64 (``WIDTH = 4`` slots, child boxes plane-major, ``(index, count)`` in the int64 view); a leaf
slot lists instances ``top_ids[index:index+count]``. The objects' rows, triangles and triangle ids are
concatenated (float64), object ``b`` owning rows ``obj_rows[b]:obj_rows[b+1]`` and triangles
``obj_tris[b]:obj_tris[b+1]``; their slot references are relative to the object, so the object's walk
runs on slices.
"""

from __future__ import annotations

import numpy as np
from .._config import RAY_CHUNK, kernel
from .._kernels.hits import no_hit, sort_hits, take_closer
from .._kernels.queries import ANY, CLOSEST, FILL, count_work, record
from ..bvh._traverse import WIDTH, _ray_start, _scale, _scratch, _walk, next_node


@kernel
def query(top_root, top_nodes, top_refs, top_ids, inst_obj, inv, prim_base, obj_rows, obj_tris, obj_roots,
          obj_scale, nodes, refs, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets, counters):
    """Every query of :mod:`spacetrees._kernels.queries` over the instances, serial over the rays.

    The kernel is serial (a ``prange`` kernel of this size takes minutes to compile on a busy 2-core
    machine) and releases the GIL: :class:`~spacetrees.instances.Instances` runs it on slices of the
    rays from a pool of Python threads.

    Primitive ids written are those of the flattened scene: ``prim_base[k] + p`` for triangle ``p``
    of instance ``k``'s object. ``inv`` is ``(n_instances, 3, 4)``: the top three rows of ``M^-1``.
    """
    n = O.shape[0]
    W = WIDTH
    empty = top_nodes.shape[0] == 0
    scale = _scale(top_root)
    for c in range((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack_i, stack_c, stack_t, hit_t, hit_i, hit_c = _scratch()
        b_si, b_sc, b_st, b_ht, b_hi, b_hc = _scratch()
        o1 = np.empty((1, 3))
        d1 = np.empty((1, 3))
        lo1 = np.empty(1)
        hi1 = np.empty(1)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            offset = 0
            if mode == FILL:
                offset = offsets[i]
                if offsets[i + 1] == offset:
                    continue
            best_t, best_p, bu, bv, hits, visits, tests, _ = no_hit()
            (ok, tmin, tmax, ox, oy, oz, ix, iy, iz, nx, ny, nz, slack,
             kx, ky, kz, sx, sy, sz, okx, oky, okz) = _ray_start(top_root, O, D, TMIN, TMAX, i, scale, empty)
            if tmin <= tmax and not empty:
                visits += 1
            dx = D[i, 0]
            dy = D[i, 1]
            dz = D[i, 2]
            idx = 0
            cnt = 0
            sp = 0
            done = not ok
            while not done:
                if cnt > 0:
                    for j in range(idx, idx + cnt):
                        k = top_ids[j]
                        for a in range(3):
                            o1[0, a] = inv[k, a, 0] * ox + inv[k, a, 1] * oy + inv[k, a, 2] * oz + inv[k, a, 3]
                            d1[0, a] = inv[k, a, 0] * dx + inv[k, a, 1] * dy + inv[k, a, 2] * dz
                        lo1[0] = tmin
                        hi1[0] = tmax
                        b = inst_obj[k]
                        r0 = obj_rows[b]
                        r1 = obj_rows[b + 1]
                        q0 = obj_tris[b]
                        q1 = obj_tris[b + 1]
                        t, p, u, v, h, vis, tst = _walk(
                            obj_roots[b], nodes[r0:r1], refs[r0:r1], tris[q0:q1], prim_ids[q0:q1], o1, d1, lo1, hi1,
                            0, obj_scale[b], r1 == r0, mode, out_prim, out_t, offset + hits,
                            b_si, b_sc, b_st, b_ht, b_hi, b_hc)
                        visits += vis
                        tests += tst
                        if mode == CLOSEST:
                            if p >= 0:
                                best_t, best_p, bu, bv, tmax = take_closer(t, prim_base[k] + p, u, v,
                                                                           best_t, best_p, bu, bv, tmax)
                        elif mode == ANY:
                            if p >= 0:
                                best_t = t
                                best_p = prim_base[k] + p
                                done = True
                                break
                        else:
                            if mode == FILL:
                                for q in range(offset + hits, offset + hits + h):
                                    out_prim[q] += prim_base[k]
                            hits += h
                    if done:
                        break
                else:
                    visits += W
                found, idx, cnt, sp = next_node(top_nodes, top_refs, cnt == 0, idx, cnt, mode, nx, ny, nz, ox, oy, oz,
                                                ix, iy, iz, tmin, tmax, slack, stack_i, stack_c, stack_t,
                                                hit_t, hit_i, hit_c, sp)
                if not found:
                    break
            if mode == FILL:
                sort_hits(out_t, out_prim, offset, offsets[i + 1])
            record(mode, i, best_t, best_p, bu, bv, hits, out_t, out_prim, out_u, out_v)
            count_work(counters, i, visits, tests, 0)
