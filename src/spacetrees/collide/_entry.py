"""The compiled calls the Python API makes: trees as :mod:`._pack` buffers, poses as 4x4 arrays.

Each call checks its poses (finite, rigid, 4x4: any 2-D float64 layout is accepted, so one
specialisation serves every pose the API passes), places ``b`` in ``a``'s frame, tests the two root
volumes before anything is allocated (the far-pose early-out) and then walks the trees
(:mod:`._traverse`). Bad poses come back as codes, never as exceptions: the Python side then
reruns its full validation, which names the argument.

Return codes: ``-1`` no contact, ``-2`` bad ``pose_a``, ``-3`` bad ``pose_b``; a contact found by
:func:`first_b` / :func:`query` is ``i n_b + j`` (scene triangles ``i`` of ``a``, ``j`` of ``b``,
``n_b`` the scene triangles of ``b``).
"""

from __future__ import annotations

import numpy as np

from .._config import kernel
from ._kernels import obb_disjoint_rows, sphere_gap_rows
from ._pack import root_volume, unpack
from ._traverse import _overlap, collide_one, distance_trees, touching

#: Largest deviation of ``R^T R`` from the identity accepted in a rigid pose.
RIGID_TOL = 1e-6
MISS, BAD_A, BAD_B = -1, -2, -3
#: Modes of :func:`query` (bits: ``FIRST | SELF`` is the first self-intersection).
ALL, FIRST, SELF = 0, 1, 2


@kernel
def rigid(P):
    """0 when ``P`` is a finite 4x4 rigid transform, else 1."""
    if P.shape[0] != 4 or P.shape[1] != 4:
        return 1
    for i in range(4):
        for j in range(4):
            if not np.isfinite(P[i, j]):
                return 1
    if P[3, 0] != 0.0 or P[3, 1] != 0.0 or P[3, 2] != 0.0 or P[3, 3] != 1.0:
        return 1
    for i in range(3):
        for j in range(3):
            s = P[0, i] * P[0, j] + P[1, i] * P[1, j] + P[2, i] * P[2, j]
            if abs(s - (1.0 if i == j else 0.0)) > RIGID_TOL:
                return 1
    det = (P[0, 0] * (P[1, 1] * P[2, 2] - P[1, 2] * P[2, 1]) - P[0, 1] * (P[1, 0] * P[2, 2] - P[1, 2] * P[2, 0])
           + P[0, 2] * (P[1, 0] * P[2, 1] - P[1, 1] * P[2, 0]))
    return 0 if det > 0.0 else 1


@kernel
def relative(pa, pb):
    """``(code, R, t)``: ``b``'s pose in ``a``'s frame (``pa^-1 pb``); code 1/2 names a bad pose."""
    R = np.empty((3, 3))
    t = np.empty(3)
    if rigid(pa):
        return 1, R, t
    if rigid(pb):
        return 2, R, t
    for i in range(3):
        for j in range(3):
            R[i, j] = pa[0, i] * pb[0, j] + pa[1, i] * pb[1, j] + pa[2, i] * pb[2, j]
        t[i] = (pa[0, i] * (pb[0, 3] - pa[0, 3]) + pa[1, i] * (pb[1, 3] - pa[1, 3])
                + pa[2, i] * (pb[2, 3] - pa[2, 3]))
    return 0, R, t


@kernel
def _split(pb):
    """``(code, R, t)`` of ``pb`` alone (``a`` at the identity)."""
    R = np.empty((3, 3))
    t = np.empty(3)
    if rigid(pb):
        return 2, R, t
    for i in range(3):
        for j in range(3):
            R[i, j] = pb[i, j]
        t[i] = pb[i, 3]
    return 0, R, t


@kernel
def _walk(buf_a, buf_b, R, t, first, faces, self_mode):
    """Contacts of the trees of two buffers (``b`` placed by ``R, t``), as scene triangle pairs; the
    root pair is tested before anything is allocated for the walk (the far-pose early-out)."""
    vrefs_a, sph_a, obb_a, tris_a, ids_a = unpack(buf_a)
    vrefs_b, sph_b, obb_b, tris_b, ids_b = unpack(buf_b)
    use_obb = buf_a[2] != 0 and buf_b[2] != 0
    ra = vrefs_a.shape[0] - 1
    rb = vrefs_b.shape[0] - 1
    if vrefs_a[ra, 1] < 0 or vrefs_b[rb, 1] < 0 or (
            not self_mode and not _overlap(sph_a, obb_a, ra, sph_b, obb_b, rb, R, t, use_obb)):
        return np.empty((0, 2), np.int64)
    return collide_one(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb,
                       first, faces, self_mode, np.bool_(True))


@kernel
def _roots_apart(buf_a, buf_b, pb):
    """Are the root volumes of the two trees apart (or a tree empty), ``a`` at the identity and ``b``
    at ``pb``? Read from the buffers' copies of their roots and on views of the pose: nothing is
    allocated and no buffer is cut into arrays, so a call that ends here (the far poses a planner
    asks most) costs little more than the call itself."""
    empty_a, ca, rad_a, box_a = root_volume(buf_a)
    empty_b, cb, rad_b, box_b = root_volume(buf_b)
    if empty_a or empty_b:
        return True
    R = pb[:3, :3]
    t = pb[:3, 3]
    if sphere_gap_rows(ca, rad_a, cb, rad_b, R, t) > 0.0:
        return True
    return buf_a[2] != 0 and buf_b[2] != 0 and obb_disjoint_rows(box_a, box_b, R, t)


@kernel
def first_b(buf_a, buf_b, pb):
    """First contact, ``a`` at the identity and ``b`` at ``pb`` (the code, see the module)."""
    if rigid(pb):
        return BAD_B
    if _roots_apart(buf_a, buf_b, pb):
        return MISS
    code, R, t = _split(pb)
    pairs = _walk(buf_a, buf_b, R, t, np.bool_(True), np.zeros((0, 3), np.int64), np.bool_(False))
    if len(pairs) == 0:
        return MISS
    return pairs[0, 0] * buf_b[3] + pairs[0, 1]


@kernel
def all_b(buf_a, buf_b, pb):
    """Every contact, ``a`` at the identity and ``b`` at ``pb``: ``(code, pairs)`` as :func:`query`
    answers ``ALL`` (the roots tested first, with nothing allocated)."""
    if rigid(pb):
        return BAD_B, None
    if _roots_apart(buf_a, buf_b, pb):
        return MISS, None
    code, R, t = _split(pb)
    pairs = _walk(buf_a, buf_b, R, t, np.bool_(False), np.zeros((0, 3), np.int64), np.bool_(False))
    if len(pairs) == 0:
        return MISS, None
    return 0, pairs


@kernel
def query(buf_a, buf_b, pa, pb, faces, mode):
    """One entry for the other collision queries: ``(code, pairs)``.

    ``mode`` :data:`FIRST`: the first contact, as a code (see the module), pairs ``None``;
    :data:`ALL`: every contact, pairs ``(k, 2)`` of scene triangles, unsorted (``None`` when there is
    none: no array to hand back; the caller sorts, so no sort is compiled here); :data:`SELF`:
    self-collision of ``a`` (``b`` and the poses are not read), triangles sharing a vertex (``faces``, per stored triangle) excluded, each
    pair once with the smaller scene index first.
    """
    self_mode = (mode & SELF) != 0
    first = (mode & FIRST) != 0
    if self_mode:
        R = np.eye(3)
        t = np.zeros(3)
    else:
        code, R, t = relative(pa, pb)
        if code:
            return -1 - code, None
    pairs = _walk(buf_a, buf_b, R, t, first, faces, self_mode)
    if len(pairs) == 0:
        return MISS, None
    if first:
        return pairs[0, 0] * buf_b[3] + pairs[0, 1], None
    return 0, pairs


@kernel
def distance_ab(buf_a, buf_b, pa, pb):
    """``(code, d, point_a, point_b, i, j)`` in world coordinates (``i = -1`` when a tree is empty)."""
    code, R, t = relative(pa, pb)
    x = np.zeros(3)
    y = np.zeros(3)
    if code:
        return -1 - code, np.inf, x, y, -1, -1
    vrefs_a, sph_a, obb_a, tris_a, ids_a = unpack(buf_a)
    vrefs_b, sph_b, obb_b, tris_b, ids_b = unpack(buf_b)
    use_obb = buf_a[2] != 0 and buf_b[2] != 0
    d, p, q, i, j = touching(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb)
    if i < 0:  # apart: branch and bound
        d, p, q, i, j = distance_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R,
                                       t, use_obb)
    for k in range(3):  # back to the world
        x[k] = pa[k, 0] * p[0] + pa[k, 1] * p[1] + pa[k, 2] * p[2] + pa[k, 3]
        y[k] = pa[k, 0] * q[0] + pa[k, 1] * q[1] + pa[k, 2] * q[2] + pa[k, 3]
    return 0, d, x, y, i, j
