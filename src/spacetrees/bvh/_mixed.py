"""Different bounding volumes at different levels of one BVH (the lecture's slide on bounding volumes).

``build(scene, "bvh", volume=("sphere", "sphere", "aabb"))`` tests spheres at the root and the first
level of slots and boxes below (the last entry holds for every deeper level);
``build(scene, "bvh", hierarchy="model", model_volume="sphere")`` puts spheres on the model's own
levels (the node and grouping rows of :mod:`._model`) and ``volume`` on the SAH subtrees below.

Each volume id (slot ``s`` of row ``r`` is ``WIDTH r + s``, the root ``WIDTH R``, as in
:mod:`._volumes`) gets a kind; the fitted volumes are those of :func:`._volumes.fit_volumes` (Ritter
spheres, the vertices' boxes, covariance OBBs), taken per kind, and the ray walk is the volume walk of
:mod:`._traverse_volumes` with ``vkind = MIXED``, which reads each volume's kind from a third column of
``vrefs``. Levels are counted as in :func:`._volumes.fit_report`: the root volume is level 0, the
slots of row 0 level 1, and so on.
"""

from __future__ import annotations

import numpy as np

from .._validate import check_choice
from . import _volumes
from ._traverse import WIDTH


def parse(volume, model_volume, hierarchy):
    """Check the ``volume`` / ``model_volume`` options: ``None`` for one volume type everywhere (the
    BVH's own paths), else ``(levels, model_kind)`` with ``levels`` a tuple of kind names.

    Raises
    ------
    ValueError
        Naming ``volume`` or ``model_volume``.
    """
    kinds = tuple(_volumes.KINDS)
    if model_volume is not None:
        check_choice("model_volume", model_volume, kinds)
        if hierarchy != "model":
            raise ValueError(f"model_volume needs hierarchy='model', got hierarchy={hierarchy!r}")
    if isinstance(volume, str):
        check_choice("volume", volume, kinds)
        return None if model_volume is None else ((volume,), model_volume)
    if not isinstance(volume, (list, tuple)) or not volume or not all(isinstance(v, str) for v in volume):
        raise ValueError(f"volume must be one of {kinds} or a non-empty sequence of them (one per level), "
                         f"got {volume!r}")
    for v in volume:
        check_choice("volume", v, kinds)
    return tuple(volume), model_volume


def row_levels(refs, used):
    """Level of the slots of each row: 1 for row 0, one more per row below (rows follow their parent)."""
    R = len(refs)
    level = np.ones(R, np.int64)
    inner = used & (refs[..., 1] == 0)
    for r in range(R):
        level[refs[r, inner[r], 0]] = level[r] + 1
    return level


def kinds(refs, used, levels, model_kind=None, model_rows=()):
    """``(V,)`` int64 volume kind per volume id (``V = WIDTH R + 1``) for the per-level names
    ``levels`` and, on the model's rows and the root, ``model_kind``."""
    R = len(refs)
    codes = np.array([_volumes.KINDS[v] for v in levels], np.int64)
    out = np.empty(WIDTH * R + 1, np.int64)
    lv = np.minimum(row_levels(refs, used), len(codes) - 1)
    out[: WIDTH * R] = np.repeat(codes[lv], WIDTH)
    out[-1] = codes[0]
    if model_kind is not None:
        code = _volumes.KINDS[model_kind]
        for r in model_rows:
            out[WIDTH * r: WIDTH * (r + 1)] = code
        out[-1] = code
    return out


def fit(root, nodes, refs_view, tris, vkinds):
    """:class:`._volumes.VolumeLayout` of a mixed tree: spheres everywhere (they bound the distance
    queries), and in ``obbs`` the oriented box where the kind is ``"obb"``, the vertices' axis box
    elsewhere (so box levels are tested as boxes)."""
    boxes = _volumes.fit_volumes(root, nodes, refs_view, tris, "aabb")
    if not np.any(vkinds == _volumes.OBB):
        return boxes
    oriented = _volumes.fit_volumes(root, nodes, refs_view, tris, "obb")
    obbs = np.where((vkinds == _volumes.OBB)[:, None], oriented.obbs, boxes.obbs)
    return _volumes.VolumeLayout(boxes.vrefs, boxes.spheres, np.ascontiguousarray(obbs), boxes.ranges)


def ray_refs(vl, vkinds):
    """``(V, 3)`` int64: ``vrefs`` with each volume's kind in the third column (``vkind = MIXED``)."""
    return np.ascontiguousarray(np.column_stack([vl.vrefs, vkinds]))
