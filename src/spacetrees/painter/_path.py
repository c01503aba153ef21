"""Cameras for the painter: a scene's default view, and the views along a fly-through."""

from __future__ import annotations

import numpy as np

from ..camera import Camera


def default_camera(scene, size, fov=None):
    """The scene's default view at ``size`` (``(w, h)``), with the vertical field of view ``fov`` when given."""
    w, h = size
    cam = Camera.default_for(scene, w, h)
    if fov is not None:
        cam = Camera(cam.eye, cam.target, cam.up, fov, w, h)
    return cam


def camera_path(scene, frames, size, fov=None):
    """Cameras along a fly-through: the scene's ``camera_path`` when it has one (walking through the
    rooms of the building, looking ahead), else an orbit around the default view's target."""
    w, h = size
    path = scene.camera_path
    cams = []
    if path is not None and len(path) >= 2:
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        along = np.linspace(0, s[-1], frames, endpoint=False)
        ahead = 0.25 * float(seg.mean())
        f = fov if fov is not None else 70.0
        for a in along:
            eye = np.array([np.interp(a, s, path[:, k]) for k in range(3)])
            look = np.array([np.interp(min(a + ahead, s[-1]), s, path[:, k]) for k in range(3)])
            if np.linalg.norm(look - eye) < 1e-6:
                look = eye + (path[-1] - path[-2])
            cams.append(Camera(eye, look, (0, 0, 1), f, w, h))
        return cams
    base = default_camera(scene, size, fov)
    rel = base.eye - base.target
    for k in range(frames):
        ang = 2 * np.pi * k / frames
        c, sn = np.cos(ang), np.sin(ang)
        eye = base.target + np.array([c * rel[0] - sn * rel[1], sn * rel[0] + c * rel[1], rel[2]])
        cams.append(Camera(eye, base.target, base.up, base.fov, w, h))
    return cams
