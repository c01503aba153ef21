"""The built-in ``whitted`` scene: glass and mirror objects over a chequered floor, after the
pictures of Whitted (1980), with the Utah teapot."""

from __future__ import annotations

import numpy as np

from .._validate import check_int
from ..demo import _merge
from ..teapot import teapot
from .materials import DirectionalLight, Material, Materials, PointLight


def _icosphere(subdivisions, radius, centre):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(centre, float), np.asarray(m.faces, np.int64)


def _floor(tiles, size):
    """Two meshes of square tiles in the plane z = 0 (the light and the dark squares of a chequerboard)."""
    out = ([], []), ([], [])
    half = tiles * size / 2
    for i in range(tiles):
        for j in range(tiles):
            x0, y0 = i * size - half, j * size - half
            verts, faces = out[(i + j) % 2]
            base = 4 * len(verts)
            verts.append([(x0, y0, 0), (x0 + size, y0, 0), (x0 + size, y0 + size, 0), (x0, y0 + size, 0)])
            faces.append([(base, base + 1, base + 2), (base, base + 2, base + 3)])
    return [(np.array(v, float).reshape(-1, 3), np.array(f, np.int64).reshape(-1, 3)) for v, f in out]


def whitted_scene(teapot_subdivisions=8, sphere_subdivisions=4, analytic_spheres=False):
    """The Whitted scene: a glass sphere, a mirror sphere, a glass block and a glossy Utah teapot on a
    chequered floor, lit by a point light and a directional light.

    Parameters
    ----------
    teapot_subdivisions : int
        Quads per Bezier patch side of the teapot (:func:`spacetrees.teapot.teapot`).
    sphere_subdivisions : int
        Icosphere level of the spheres (``20 * 4**k`` triangles each).
    analytic_spheres : bool
        Make the glass and mirror spheres analytic spheres (``Scene(spheres=...)``, exact normals)
        instead of icospheres; their geometry ids and names stay the same.

    Returns
    -------
    scene : Scene
        z up, with a ``default_view``; geometries ``floor_light``, ``floor_dark``, ``glass_sphere``,
        ``mirror_sphere``, ``glass_block``, ``teapot``.
    materials : Materials
    lights : list of PointLight and DirectionalLight

    Examples
    --------
    >>> from spacetrees.whitted import whitted_scene
    >>> scene, materials, lights = whitted_scene(teapot_subdivisions=2, sphere_subdivisions=1)
    >>> scene.names[2:4], materials["glass_sphere"].transparency > 0.8, len(lights)
    (['glass_sphere', 'mirror_sphere'], True, 2)
    """
    ts = check_int("teapot_subdivisions", teapot_subdivisions, 1, 64)
    ss = check_int("sphere_subdivisions", sphere_subdivisions, 0, 6)
    import trimesh

    (lv, lf), (dv, df) = _floor(12, 1.0)
    gv, gf = _icosphere(ss, 0.8, (-0.9, -0.6, 0.8))
    mv, mf = _icosphere(ss, 0.9, (1.3, 1.5, 0.9))
    block = trimesh.creation.box(extents=(0.9, 0.9, 0.9))
    block.apply_transform(trimesh.transformations.rotation_matrix(np.radians(30), (0, 0, 1)))
    block.apply_translation((-2.2, 1.3, 0.451))  # lifted off the floor: no coplanar faces
    tv, tf = teapot(ts)
    tv = tv * 0.42 + np.array([1.4, -1.3, 0.001])
    parts = [("floor_light", lv, lf), ("floor_dark", dv, df), ("glass_sphere", gv, gf), ("mirror_sphere", mv, mf),
             ("glass_block", np.asarray(block.vertices), np.asarray(block.faces)), ("teapot", tv, tf)]
    spheres = None
    if analytic_spheres:  # same ids and names: the icospheres' places keep no triangles
        spheres = (np.array([(-0.9, -0.6, 0.8), (1.3, 1.5, 0.9)]), np.array([0.8, 0.9]), np.array([2, 3]))
        parts[2] = ("glass_sphere", np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        parts[3] = ("mirror_sphere", np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    scene = _merge(parts)
    if spheres is not None:
        from ..scene import Scene

        scene = Scene(scene.vertices, scene.faces, scene.geom, scene.names, spheres=spheres)
    scene.up = (0.0, 0.0, 1.0)
    scene.default_view = {"eye": (0.6, -7.2, 3.4), "target": (0.0, 0.2, 0.6), "fov": 42.0}
    materials = Materials(scene.names, {
        "floor_light": Material(diffuse=(0.85, 0.82, 0.75), specular=0.2, shininess=40, reflectivity=0.15),
        "floor_dark": Material(diffuse=(0.15, 0.18, 0.35), specular=0.2, shininess=40, reflectivity=0.15),
        "glass_sphere": Material(diffuse=(1.0, 1.0, 1.0), ambient=0.0, specular=0.8, shininess=200,
                                 reflectivity=0.02, transparency=0.95, ior=1.5, smooth=True),
        "mirror_sphere": Material(diffuse=(0.9, 0.9, 0.9), specular=0.6, shininess=120, reflectivity=0.85,
                                  smooth=True),
        "glass_block": Material(diffuse=(0.9, 1.0, 0.95), ambient=0.0, specular=0.8, shininess=200,
                                transparency=0.9, ior=1.5),
        "teapot": Material(diffuse=(0.75, 0.22, 0.12), specular=0.7, shininess=60, reflectivity=0.2, smooth=True),
    })
    lights = [PointLight((-3.0, -4.0, 6.0), (0.85, 0.85, 0.8)), DirectionalLight((0.4, 0.6, -1.0), (0.3, 0.3, 0.35))]
    return scene, materials, lights
