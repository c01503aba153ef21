"""Drawing with matplotlib: the shaded mesh, the structure's lines projected over it, heat maps of the
per-ray work counters, each an exact ``W x H`` RGB image with its legend inset."""

from __future__ import annotations

import numpy as np


def _figure(width, height):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_axis_off()
    return fig, ax


def _to_array(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _legend(fig, mappable, label, height, integer=False):
    """A small horizontal colour bar with its label, inset at the bottom right (integer ticks for
    levels)."""
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import MaxNLocator

    size = max(3.0, min(9.0, height / 40))
    ax = fig.axes[0]
    ax.add_patch(Rectangle((0.5, 0.0), 0.5, 0.16, transform=ax.transAxes, facecolor="black", alpha=0.6,
                           edgecolor="none", zorder=10))
    cax = fig.add_axes((0.54, 0.05, 0.42, 0.03))
    bar = fig.colorbar(mappable, cax=cax, orientation="horizontal")
    if integer:
        bar.locator = MaxNLocator(integer=True, nbins=4)
        bar.update_ticks()
    bar.ax.tick_params(labelsize=size, colors="white", length=2, pad=1)
    bar.ax.xaxis.set_label_position("top")
    bar.set_label(label, fontsize=size, color="white", labelpad=1)
    bar.outline.set_edgecolor("white")
    return bar


def shade(accel, camera, hits=None):
    """(H, W) grey levels of the mesh seen by ``camera`` (headlight shading, background 0)."""
    o, d = camera.rays()
    if hits is None:
        hits = accel.intersect(o, d)
    cos = np.abs(np.sum(hits.normal * d, axis=1))
    grey = np.where(hits.hit, 0.25 + 0.65 * cos, 0.0)
    return grey.reshape(camera.height, camera.width)


def project_segments(camera, segs):
    """Pixel coordinates (s', 2, 2) of 3-D segments (s, 2, 3), clipped to just in front of the eye;
    also returns the indices of the segments kept."""
    segs = np.asarray(segs, np.float64).reshape(-1, 2, 3)
    if len(segs) == 0:
        return np.zeros((0, 2, 2)), np.zeros(0, np.int64)
    f = camera.forward
    z = (segs - camera.eye) @ f  # (s, 2)
    scale = max(float(np.abs(segs).max()), 1.0)
    near = 1e-4 * scale
    keep = (z > near).any(axis=1)
    segs, z = segs[keep], z[keep]
    idx = np.flatnonzero(keep)
    a, b = segs[:, 0], segs[:, 1]
    za, zb = z[:, 0], z[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.clip((near - za) / (zb - za), 0.0, 1.0)
        w2 = np.clip((near - zb) / (za - zb), 0.0, 1.0)
    a0 = a
    a = np.where((za < near)[:, None], a + (b - a) * w[:, None], a)
    b = np.where((zb < near)[:, None], b + (a0 - b) * w2[:, None], b)
    pa, _ = camera.project(a)
    pb, _ = camera.project(b)
    out = np.stack([pa, pb], 1)
    # drop segments entirely far outside the picture (keeps matplotlib's clipping cheap)
    lim = 4.0 * max(camera.width, camera.height)
    ok = np.all(np.isfinite(out), axis=(1, 2)) & (np.abs(out) < 1e7).all(axis=(1, 2))
    cx, cy = camera.width / 2, camera.height / 2
    ok &= ~(((out[..., 0] - cx) > lim).all(1) | ((cx - out[..., 0]) > lim).all(1)
            | ((out[..., 1] - cy) > lim).all(1) | ((cy - out[..., 1]) > lim).all(1))
    return out[ok], idx[ok]


def structure_picture(accel, camera, max_level=None, max_boxes=20000):
    """The mesh with ``accel``'s partition of space drawn over it.

    Parameters
    ----------
    accel : Accelerator
    camera : Camera
        Its size is the picture's size.
    max_level : int, optional
        Deepest level drawn (see :func:`spacetrees.show.outline`).
    max_boxes : int
        Cap on the boxes or cells drawn.

    Returns
    -------
    (H, W, 3) uint8
    """
    from matplotlib.collections import LineCollection
    from matplotlib import cm, colors

    from ._outline import outline

    segs, level, label = outline(accel, max_level, max_boxes)
    grey = shade(accel, camera)
    fig, ax = _figure(camera.width, camera.height)
    ax.imshow(grey, cmap="gray", vmin=0, vmax=1, extent=(0, camera.width, camera.height, 0), interpolation="nearest")
    p2, idx = project_segments(camera, segs)
    top = int(level.max()) if len(level) else 0
    norm = colors.Normalize(vmin=0, vmax=max(top, 1))
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    if len(p2):
        lw = max(0.3, min(1.0, camera.height / 400))
        ax.add_collection(LineCollection(p2, colors=cmap(norm(level[idx])), linewidths=lw, alpha=0.8))
    _legend(fig, cm.ScalarMappable(norm=norm, cmap=cmap), f"{accel.NAME}: {label}", camera.height, integer=True)
    return _to_array(fig)


def heatmap_picture(accel, camera, counter="nodes"):
    """Per-pixel work of the closest-hit query as a colour map with a legend.

    Parameters
    ----------
    accel : Accelerator
    camera : Camera
    counter : {"nodes", "tests"}
        Boxes or cells visited per ray, or ray/triangle tests per ray.

    Returns
    -------
    image : (H, W, 3) uint8
    values : (H, W) int64
        The counter per pixel.
    """
    from matplotlib import colors

    if counter not in ("nodes", "tests"):
        raise ValueError(f"counter must be 'nodes' or 'tests', got {counter!r}")
    o, d = camera.rays()
    _, stats = accel.intersect(o, d, stats=True)
    values = getattr(stats, counter).reshape(camera.height, camera.width)
    fig, ax = _figure(camera.width, camera.height)
    # the colour scale ends at the 99.5th percentile, so that a few outlier pixels do not darken the rest
    top = max(float(np.percentile(values, 99.5)), 1.0)
    norm = colors.Normalize(vmin=0, vmax=top)
    im = ax.imshow(values, cmap="inferno", norm=norm, extent=(0, camera.width, camera.height, 0), interpolation="nearest")
    what = "nodes visited" if counter == "nodes" else "triangle tests"
    clip = " (scale clipped)" if values.max() > top else ""
    _legend(fig, im, f"{accel.NAME}: {what} per ray{clip}", camera.height)
    return _to_array(fig), values


def save_png(image, path):
    """Write an (H, W, 3) uint8 image as PNG (Pillow)."""
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(image, np.uint8)).save(path)
