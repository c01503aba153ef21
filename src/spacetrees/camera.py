"""A pinhole camera that produces primary rays in scanline order."""

from __future__ import annotations

import numpy as np

from ._validate import as_float_array, check_float, check_int


def from_z_up(vectors, up):
    """Turn vectors given in a z-up frame into the frame whose up axis is ``up`` (unit).

    The rotation (Rodrigues) takes z onto ``up`` about their common normal: z-up to y-up maps
    ``(x, y, z)`` to ``(x, z, -y)``.

    Parameters
    ----------
    vectors : (..., 3) float
    up : (3,) float
    """
    v = np.asarray(vectors, float)
    up = np.asarray(up, float) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(up, z):
        return v
    if np.allclose(up, -z):
        return v * np.array([1.0, -1.0, -1.0])
    axis = np.cross(z, up)
    sin, cos = np.linalg.norm(axis), float(z @ up)
    k = axis / sin
    return v * cos + np.cross(k, v) * sin + k * (v @ k)[..., None] * (1 - cos)


class Camera:
    """Pinhole camera.

    Parameters
    ----------
    eye, target, up : (3,) float
        Position, point looked at, and up hint (must not be parallel to ``target - eye``).
    fov : float
        Vertical field of view in degrees, in (0, 180).
    width, height : int
        Image size in pixels.
    """

    def __init__(self, eye, target, up=(0.0, 0.0, 1.0), fov=45.0, width=512, height=512):
        self.eye = as_float_array(eye, "eye").reshape(-1)
        self.target = as_float_array(target, "target").reshape(-1)
        self.up = as_float_array(up, "up").reshape(-1)
        for name, vec in (("eye", self.eye), ("target", self.target), ("up", self.up)):
            if vec.shape != (3,):
                raise ValueError(f"{name} must have shape (3,), got {vec.shape}")
        self.fov = check_float("fov", fov)
        if not 0 < self.fov < 180:
            raise ValueError(f"fov must lie in (0, 180) degrees, got {fov}")
        self.width = check_int("width", width, 1, 1 << 15)
        self.height = check_int("height", height, 1, 1 << 15)
        forward = self.target - self.eye
        if not np.linalg.norm(forward) > 0:
            raise ValueError("eye and target must differ")
        self.forward = forward / np.linalg.norm(forward)
        right = np.cross(self.forward, self.up)
        if not np.linalg.norm(right) > 1e-12:
            raise ValueError("up must not be parallel to the viewing direction")
        self.right = right / np.linalg.norm(right)
        self.true_up = np.cross(self.right, self.forward)

    def rays(self, dtype=np.float64, rows=None):
        """Primary rays through the pixel centres.

        Parameters
        ----------
        dtype : dtype
        rows : slice, optional
            Only these image rows (a tile of the image; the rays are those of the whole image's rows).

        Returns
        -------
        origins : (height*width, 3) float
            All equal to ``eye``.
        directions : (height*width, 3) float
            Unit directions, row 0 at the top of the image, left to right (scanline order).
        """
        h, w = self.height, self.width
        half = np.tan(np.radians(self.fov) / 2)
        aspect = w / h
        ys = (1 - 2 * (np.arange(h)[rows if rows is not None else slice(None)] + 0.5) / h) * half
        xs = (2 * (np.arange(w) + 0.5) / w - 1) * half * aspect
        d = (self.forward[None, None, :] + xs[None, :, None] * self.right[None, None, :]
             + ys[:, None, None] * self.true_up[None, None, :]).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.eye, d.shape).astype(dtype)
        return np.ascontiguousarray(o), np.ascontiguousarray(d.astype(dtype))

    def frustum_planes(self, near=0.0, far=np.inf):
        """The view frustum as inward planes ``n.x + d >= 0`` with unit normals ``n``.

        Parameters
        ----------
        near, far : float
            Distances along the view axis that bound the frustum (``near = 0``: the plane through the
            eye; ``far = inf``: no far plane).

        Returns
        -------
        (k, 4) float64
            Left, right, bottom, top, near and (when finite) far planes, each row ``nx, ny, nz, d``.

        Examples
        --------
        >>> import spacetrees as st
        >>> cam = st.Camera((0, 0, 0), (1, 0, 0), fov=90, width=4, height=4)
        >>> planes = cam.frustum_planes(far=10.0)
        >>> planes.shape, bool((planes[:, :3] @ [5.0, 0, 0] + planes[:, 3] >= 0).all())
        ((6, 4), True)
        """
        near = check_float("near", near, 0.0)
        if isinstance(far, bool) or not isinstance(far, (int, float, np.integer, np.floating)):
            raise TypeError(f"far must be a number, got {type(far).__name__}")
        far = float(far)
        if not far > near:
            raise ValueError(f"far must exceed near, got near={near}, far={far}")
        half = np.tan(np.radians(self.fov) / 2)
        hx = half * self.width / self.height
        f, r, u, e = self.forward, self.right, self.true_up, self.eye
        normals = np.array([r + hx * f, -r + hx * f, u + half * f, -u + half * f, f] + ([-f] if np.isfinite(far) else []))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        d = -(normals @ e)
        d[4] -= near
        if np.isfinite(far):
            d[5] += far
        return np.ascontiguousarray(np.column_stack([normals, d]))

    def project(self, points):
        """Pixel coordinates ``(x, y)`` and depth along the view axis of (n, 3) points."""
        p = np.asarray(points, np.float64) - self.eye
        z = p @ self.forward
        half = np.tan(np.radians(self.fov) / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (p @ self.right) / (z * half * self.width / self.height)
            y = (p @ self.true_up) / (z * half)
        px = (x + 1) * 0.5 * self.width
        py = (1 - y) * 0.5 * self.height
        return np.stack([px, py], axis=1), z

    @classmethod
    def default_for(cls, scene, width=512, height=512, fov=45.0, direction=(1.0, -1.6, 0.9), up=None):
        """A camera that frames ``scene`` (or its ``default_view`` when it has one).

        Parameters
        ----------
        scene : Scene
        width, height : int
        fov : float
            Vertical field of view in degrees.
        direction : (3,) float
            From the scene's centre towards the eye, in a z-up frame.
        up : (3,) float, optional
            Up axis of the scene; default ``scene.up`` when set (meshes read by :func:`load`), else z.
            ``direction`` is turned with it (z-up to y-up maps ``(x, y, z)`` to ``(x, z, -y)``).

        Returns
        -------
        Camera

        Examples
        --------
        >>> import spacetrees as st
        >>> cam = st.Camera.default_for(st.demo_scene("cornell"), 64, 48)
        >>> origins, directions = cam.rays()
        >>> directions.shape
        (3072, 3)
        """
        view = scene.default_view
        if view is not None:
            return cls(view["eye"], view["target"], view.get("up", (0, 0, 1)), view.get("fov", fov), width, height)
        up = np.asarray(up if up is not None else (scene.up or (0.0, 0.0, 1.0)), float)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or not np.any(up):
            raise ValueError(f"up must be a non-zero finite 3-vector, got {up!r}")
        up = up / np.linalg.norm(up)
        lo, hi = scene.bounds
        centre = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
        direction = np.asarray(direction, float)
        direction = direction / np.linalg.norm(direction)
        direction = from_z_up(direction, up)
        dist = radius / np.sin(np.radians(fov) / 2) * 1.05
        return cls(centre + direction * dist, centre, up, fov, width, height)

    def __repr__(self):
        return f"Camera(eye={self.eye.tolist()}, target={self.target.tolist()}, fov={self.fov}, {self.width}x{self.height})"
