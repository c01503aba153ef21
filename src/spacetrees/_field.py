"""The signed distance on a slice through a mesh, as a picture: ``spacetrees info MESH --distance-field``."""

from __future__ import annotations

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


def slice_points(scene, axis, size, at=None, pad=0.1):
    """Grid points of the slice ``x[axis] = at`` (default: the middle of the bounds) over the other two
    axes' bounds enlarged by ``pad`` of their extent: ``(points (h, w, 3), extent, (a, b), at)``."""
    lo, hi = (np.asarray(b, np.float64) for b in scene.bounds)
    k = AXES[axis]
    a, b = [q for q in range(3) if q != k]
    ext = np.maximum(hi - lo, 1e-12)
    lo2, hi2 = lo - pad * ext, hi + pad * ext
    at = 0.5 * (lo[k] + hi[k]) if at is None else float(at)
    w, h = size
    xs = np.linspace(lo2[a], hi2[a], w)
    ys = np.linspace(lo2[b], hi2[b], h)
    P = np.empty((h, w, 3))
    P[..., k] = at
    P[..., a] = xs[None, :]
    P[..., b] = ys[:, None]
    return P, (lo2[a], hi2[a], lo2[b], hi2[b]), (a, b), at


def distance_field_png(accel, path, axis="z", size=(512, 512), at=None, threads=None):
    """Write a PNG of the signed distance (negative inside) of ``accel``'s mesh on the slice
    ``x[axis] = at``: a diverging colour map (blue inside, red outside) with the zero contour (the
    surface) in black. Returns the field ``(h, w)``."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not accel.supports("signed_distance"):
        from .accel import structures

        raise ValueError(f"structure {accel.NAME!r} has no signed distance; use one of {structures('signed_distance')}")
    P, extent, (a, b), at = slice_points(accel.scene, axis, size, at)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # an open mesh: the winding number's guess, shown as is
        field = accel.signed_distance(P, threads=threads)
    lim = float(np.abs(field).max()) or 1.0
    fig, ax = plt.subplots(figsize=(size[0] / 100 + 1.5, size[1] / 100 + 0.6), dpi=100)
    im = ax.imshow(field, origin="lower", extent=extent, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="equal")
    if field.min() < 0 < field.max():
        ax.contour(field, levels=[0.0], colors="k", linewidths=1.0, extent=extent, origin="lower")
    names = "xyz"
    ax.set_xlabel(names[a])
    ax.set_ylabel(names[b])
    ax.set_title(f"signed distance on {axis} = {at:.4g} (negative inside)")
    fig.colorbar(im, ax=ax, shrink=0.85)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return field
