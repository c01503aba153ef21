"""Pictures of the 2-D teaching scene with its quadtree cells, k-d tree splits or BSP lines."""

from __future__ import annotations

import numpy as np

from ._tree import STRUCTURES, QuadTree


def _view(points, segments, pad=0.04):
    pts = [np.asarray(points, float).reshape(-1, 2), np.asarray(segments, float).reshape(-1, 2)]
    allp = np.concatenate(pts) if sum(len(p) for p in pts) else np.zeros((1, 2))
    lo, hi = allp.min(0), allp.max(0)
    ext = max(float((hi - lo).max()), 1e-9)
    c = (lo + hi) / 2
    return c - ext / 2 * (1 + pad), c + ext / 2 * (1 + pad)


def _clip_line(n, d, halves, lo, hi):
    """The part of the line ``n.x + d = 0`` inside the box ``lo..hi`` and the half-planes ``m.x + e >= 0``."""
    p0 = -d * n  # the line's point nearest the origin (|n| = 1)
    t = np.array([-n[1], n[0]])
    big = 4.0 * float(np.abs(np.r_[lo, hi]).max() + np.linalg.norm(p0) + 1)
    t0, t1 = -big, big
    cons = [(np.array([1.0, 0.0]), -lo[0]), (np.array([-1.0, 0.0]), hi[0]),
            (np.array([0.0, 1.0]), -lo[1]), (np.array([0.0, -1.0]), hi[1])] + list(halves)
    for m, e in cons:
        a = float(m @ t)
        b = float(m @ p0 + e)
        if abs(a) < 1e-15:
            if b < 0:
                return None
            continue
        r = -b / a
        if a > 0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 > t1:
            return None
    return np.array([p0 + t0 * t, p0 + t1 * t])


def structure_lines(points, segments, structure, leaf_size=4):
    """2-D segments ``(s, 2, 2)`` drawing ``structure``'s partition, with (s,) depths and a label."""
    points = np.asarray(points, float).reshape(-1, 2)
    segments = np.asarray(segments, float).reshape(-1, 2, 2)
    lines, depth = [], []
    if structure == "quadtree":
        tree = QuadTree(points, segments, leaf_size=leaf_size)
        boxes, dep, _ = tree.cells()
        for (x0, y0, x1, y1), d in zip(boxes, dep):
            lines += [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]
            depth += [d] * 4
        label = f"quadtree depth ({len(boxes)} cells, points + segments)"
    elif structure == "kdtree":
        from ..neighbors import KDTree

        if len(points):
            L = KDTree(points, leafsize=leaf_size, compact_nodes=False).layout
            node_depth = np.zeros(len(L.child), np.int64)
            for k in range(len(L.child)):
                c = L.child[k]
                if c >= 0:
                    node_depth[c] = node_depth[c + 1] = node_depth[k] + 1
                    ax, s = int(L.split_dim[k]), float(L.split[k])
                    lo, hi = L.lo[k], L.hi[k]
                    if ax == 0:
                        lines.append(((s, lo[1]), (s, hi[1])))
                    else:
                        lines.append(((lo[0], s), (hi[0], s)))
                    depth.append(node_depth[k])
        label = "k-d depth (points)"
    elif structure == "bsp":
        from ..bsp import BSP2D

        if len(segments):
            tree = BSP2D(segments)
            L = tree.layout
            lo, hi = _view(points, segments, 0.0)
            stack = [(0, [], 0)]
            while stack:
                node, halves, dd = stack.pop()
                if node < 0:
                    continue
                n, d = L.planes[node, :2], float(L.planes[node, 3])
                nn = float(np.linalg.norm(n))
                n, d = n / nn, d / nn
                seg = _clip_line(n, d, halves, lo, hi)
                if seg is not None:
                    lines.append(tuple(map(tuple, seg)))
                    depth.append(dd)
                stack.append((int(L.children[node, 0]), halves + [(n, d)], dd + 1))
                stack.append((int(L.children[node, 1]), halves + [(-n, -d)], dd + 1))
        label = "BSP depth (segments' lines)"
    else:
        raise ValueError(f"structure must be one of {', '.join(STRUCTURES)}, got {structure!r}")
    return np.array(lines, float).reshape(-1, 2, 2), np.array(depth, np.int64), label


def _figure(points, segments, size):
    from ..show._draw import _figure as fig3

    w, h = size
    fig, ax = fig3(w, h)
    lo, hi = _view(points, segments)
    # equal aspect: widen the shorter side of the view to the picture's aspect
    span = hi - lo
    aspect = w / h
    if span[0] / span[1] < aspect:
        c = (lo[0] + hi[0]) / 2
        lo[0], hi[0] = c - span[1] * aspect / 2, c + span[1] * aspect / 2
    else:
        c = (lo[1] + hi[1]) / 2
        lo[1], hi[1] = c - span[0] / aspect / 2, c + span[0] / aspect / 2
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_facecolor("white")
    fig.patch.set_facecolor("white")
    return fig, ax, (lo, hi)


def picture(points, segments, structure="quadtree", size=(512, 512), leaf_size=4):
    """The 2-D scene with ``structure``'s partition drawn over it, coloured by depth, with a legend.

    Parameters
    ----------
    points : (n, 2) float
    segments : (s, 2, 2) float
    structure : {"quadtree", "kdtree", "bsp"}
    size : (int, int)
        ``(W, H)`` of the picture.
    leaf_size : int
        Bucket size of the quadtree and the k-d tree.

    Returns
    -------
    (H, W, 3) uint8
    """
    from matplotlib import cm, colormaps, colors
    from matplotlib.collections import LineCollection

    from ..show._draw import _legend, _to_array

    lines, depth, label = structure_lines(points, segments, structure, leaf_size)
    points = np.asarray(points, float).reshape(-1, 2)
    segments = np.asarray(segments, float).reshape(-1, 2, 2)
    fig, ax, _ = _figure(points, segments, size)
    norm = colors.Normalize(0, max(int(depth.max()) if len(depth) else 1, 1))
    cmap = colormaps["viridis"]
    lw = max(0.4, min(1.5, size[1] / 300))
    if len(lines):
        ax.add_collection(LineCollection(lines, colors=cmap(norm(depth)), linewidths=lw))
    if len(segments):
        ax.add_collection(LineCollection(segments, colors="black", linewidths=2 * lw))
    if len(points):
        ax.scatter(points[:, 0], points[:, 1], s=max(1.0, size[1] / 80), c="crimson", linewidths=0, zorder=3)
    _legend(fig, cm.ScalarMappable(norm=norm, cmap=cmap), label, size[1], integer=True)
    return _to_array(fig)


def heatmap(points, size=(512, 512), leaf_size=4):
    """Cells visited by the quadtree's nearest-point query from each pixel centre, with a legend.

    Returns
    -------
    image : (H, W, 3) uint8
    visits : (H, W) int64
    """
    from matplotlib import colors

    from ..show._draw import _legend, _to_array

    points = np.asarray(points, float).reshape(-1, 2)
    w, h = size
    fig, ax, (lo, hi) = _figure(points, np.zeros((0, 2, 2)), size)
    xs = lo[0] + (np.arange(w) + 0.5) / w * (hi[0] - lo[0])
    ys = hi[1] - (np.arange(h) + 0.5) / h * (hi[1] - lo[1])
    q = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    tree = QuadTree(points, leaf_size=leaf_size)
    _, _, counters = tree.nearest(q, stats=True)
    visits = counters[:, 0].reshape(h, w)
    norm = colors.Normalize(0, max(int(visits.max()), 1))
    im = ax.imshow(visits, cmap="inferno", norm=norm, extent=(lo[0], hi[0], lo[1], hi[1]), interpolation="nearest")
    if len(points):
        ax.scatter(points[:, 0], points[:, 1], s=max(1.0, h / 120), c="cyan", linewidths=0, zorder=3)
    _legend(fig, im, f"quadtree cells per nearest-point query (mean {visits.mean():.1f})", h)
    return _to_array(fig), visits
