"""Built-in procedural scenes, reachable by name through :func:`demo_scene`."""

from __future__ import annotations

import numpy as np

from ._validate import check_float, check_int
from .scene import Scene


def _icosphere(subdivisions):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def _grid_mesh(nu, nv):
    """(nu+1)*(nv+1) vertices in [0,1]^2 and 2*nu*nv triangles."""
    u, v = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    verts = np.stack([u.ravel(), v.ravel()], 1)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return verts, faces


def _merge(parts):
    verts, faces, geom, names = [], [], [], []
    offset = 0
    for gid, (name, v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + offset)
        geom.append(np.full(len(f), gid, np.int32))
        names.append(name)
        offset += len(v)
    return Scene(np.concatenate(verts), np.concatenate(faces), np.concatenate(geom), names)


#: Object radius relative to the enclosure of the default :func:`stadium` (a teapot ~1.2 units in
#: radius in a stadium ~120 in radius).
STADIUM_SCALE = 0.01


def _scaled(parts, prefix, factor):
    """``parts`` with the vertices of those named ``prefix...`` scaled by ``factor`` about the origin."""
    return [(n, v * factor if n.startswith(prefix) else v, f) for n, v, f in parts]


def sphere(triangles=1_300_000):
    """One finely tessellated unit sphere (an icosphere with about ``triangles`` triangles).

    The subdivision level is the one whose count ``20 * 4**k`` is nearest to ``triangles`` in
    log scale, capped at level 9 (5.2M triangles).
    """
    triangles = check_int("triangles", triangles, 20, 6_000_000)
    level = int(np.clip(np.round(np.log(triangles / 20) / np.log(4)), 0, 9))
    v, f = _icosphere(level)
    s = Scene(v, f, names=["sphere"])
    s.default_view = {"eye": (2.2, -2.6, 1.4), "target": (0, 0, 0), "fov": 40.0}
    return s


def stadium(triangles=200_000, seed=0, scale=STADIUM_SCALE):
    """The lecture's "teapot in a stadium": a dense small object inside a large, sparse enclosure.

    ``scale`` is the object's radius relative to the enclosure's (default :data:`STADIUM_SCALE`,
    0.01); the teapot and the default view are scaled about the centre of the field, which the
    teapot stands on (e.g. ``scale=1e-6``: a teapot 10,000 times smaller, filling the same view).

    The Utah teapot (:mod:`spacetrees.teapot`, radius ~1) with most of the triangles sits at the centre of a stadium
    about 200 units across (field, tiered stands and four floodlight towers), a few thousand large
    triangles.
    """
    triangles = check_int("triangles", triangles, 1000, 10_000_000)
    scale = check_float("scale", scale, 1e-9)
    if scale > 1.0:
        raise ValueError(f"scale must be <= 1 (the object inside its enclosure), got {scale}")
    rng = np.random.default_rng(seed)
    parts = []
    # the field
    gv, gf = _grid_mesh(8, 8)
    field = np.column_stack([(gv - 0.5) * 140.0, np.zeros(len(gv))])
    parts.append(("field", field, gf))
    # tiered stands: a ring of sloped quads around the field
    ring, tiers = 96, 12
    ang = np.linspace(0, 2 * np.pi, ring + 1)
    r = np.linspace(75.0, 110.0, tiers + 1)
    z = np.linspace(0.0, 30.0, tiers + 1)
    A, R = np.meshgrid(ang, r, indexing="ij")
    _, Z = np.meshgrid(ang, z, indexing="ij")
    stand = np.stack([R * np.cos(A), R * np.sin(A), Z], -1).reshape(-1, 3)
    _, sf = _grid_mesh(ring, tiers)
    parts.append(("stands", stand, sf))
    # floodlight towers (thin boxes)
    import trimesh

    for k in range(4):
        a = np.pi / 4 + k * np.pi / 2
        box = trimesh.creation.box(extents=(3, 3, 60))
        box.apply_translation((118 * np.cos(a), 118 * np.sin(a), 30))
        parts.append((f"tower_{k}", np.asarray(box.vertices), np.asarray(box.faces)))
    rest = sum(len(p[2]) for p in parts)
    # the teapot: Newell's Utah teapot (spacetrees.teapot), tessellated to spend the rest of the budget
    from .teapot import teapot

    tv, tf = teapot(subdivisions=max(1, int(np.sqrt(max(triangles - rest, 64) / 64))))
    parts.append(("teapot", tv * 0.5 + np.array([0.0, 0.0, 0.002]), tf))
    k = scale / STADIUM_SCALE
    s = _merge(_scaled(parts, "teapot", k))
    s.default_view = {"eye": (7.0 * k, -9.0 * k, 4.5 * k), "target": (0.0, 0.0, 1.0 * k), "fov": 40.0}
    _ = rng
    return s


def uniform(objects=4096, subdivisions=1, seed=0):
    """Many similar small objects (icospheres) spread evenly on a jittered 3-D lattice in a cube."""
    objects = check_int("objects", objects, 1, 1_000_000)
    subdivisions = check_int("subdivisions", subdivisions, 0, 4)
    rng = np.random.default_rng(seed)
    side = int(np.ceil(objects ** (1 / 3)))
    v, f = _icosphere(subdivisions)
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:objects].astype(float)
    centres = (g + 0.5 + rng.uniform(-0.2, 0.2, g.shape)) / side * 2 - 1
    radius = 0.3 / side
    verts = (v[None, :, :] * radius + centres[:, None, :]).reshape(-1, 3)
    faces = (f[None, :, :] + len(v) * np.arange(objects)[:, None, None]).reshape(-1, 3)
    geom = np.repeat(np.arange(objects, dtype=np.int32), len(f))
    s = Scene(verts, faces, geom, [f"object_{i}" for i in range(objects)])
    s.default_view = {"eye": (2.6, -3.2, 2.0), "target": (0, 0, 0), "fov": 45.0}
    return s


def soup(triangles=500_000, size=0.02, seed=0):
    """Random triangle soup: ``triangles`` small random triangles in the unit cube."""
    triangles = check_int("triangles", triangles, 1, 20_000_000)
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 1, (triangles, 1, 3))
    tri = c + rng.normal(scale=size, size=(triangles, 3, 3))
    s = Scene(tri.reshape(-1, 3), np.arange(3 * triangles).reshape(-1, 3), names=["soup"])
    s.default_view = {"eye": (1.9, -1.2, 1.5), "target": (0.5, 0.5, 0.5), "fov": 45.0}
    return s


def cornell(seed=0):
    """A small closed box room with two blocks (a few dozen triangles), for quick tests."""
    import trimesh

    room = trimesh.creation.box(extents=(2, 2, 2))
    room.invert()
    a = trimesh.creation.box(extents=(0.6, 0.6, 1.2))
    a.apply_translation((-0.4, 0.3, -0.4))
    b = trimesh.creation.box(extents=(0.6, 0.6, 0.6))
    b.apply_translation((0.4, -0.3, -0.7))
    s = _merge([(n, np.asarray(m.vertices), np.asarray(m.faces)) for n, m in (("room", room), ("tall", a), ("short", b))])
    s.default_view = {"eye": (0.0, -0.99, 0.0), "target": (0.0, 0.0, 0.0), "fov": 70.0}
    return s


def _box(lo, hi):
    """8 vertices and 12 outward-facing triangles of an axis box."""
    import trimesh

    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return np.asarray(m.vertices), np.asarray(m.faces)


def building(rooms_x=4, rooms_y=3, room=4.0, height=3.0, wall=0.2, door=1.0, door_height=2.2, furniture=3,
             ball_subdivisions=2, seed=0):
    """A one-storey building: ``rooms_x * rooms_y`` rooms of ``room`` x ``room`` metres, thick walls
    (closed boxes) with a doorway in the middle of every inner wall, a floor and ceiling tile per
    room, and some furniture (boxes and a ball) in each room.

    The scene carries ``cells`` (:class:`~spacetrees.painter.Cells`: one cell per room, the boxes
    meeting at the wall centre planes, and one portal per doorway, its opening in that plane),
    ``camera_path`` (room centres in a snake order, for fly-throughs) and a ``default_view``.
    """
    nx = check_int("rooms_x", rooms_x, 1, 64)
    ny = check_int("rooms_y", rooms_y, 1, 64)
    S = check_float("room", room, 1e-3)
    H = check_float("height", height, 1e-3)
    t = check_float("wall", wall, 1e-4)
    dw = check_float("door", door, 1e-4)
    dh = check_float("door_height", door_height, 1e-4)
    furniture = check_int("furniture", furniture, 0, 100)
    ball_subdivisions = check_int("ball_subdivisions", ball_subdivisions, 0, 5)
    if not (dw < S - 2 * t and dh < H):
        raise ValueError("doors must fit in the walls (door < room - 2*wall, door_height < height)")
    from .painter import Cells

    rng = np.random.default_rng(seed)
    parts = []

    def add(name, lo, hi):
        v, f = _box(lo, hi)
        parts.append((name, v, f))

    half = t / 2
    # walls along x = i*S (spanning y), full length including the corners
    for i in range(nx + 1):
        x = i * S
        for j in range(ny):
            y0, y1 = j * S - half, (j + 1) * S + half
            inner = 0 < i < nx
            if inner:
                c = (j + 0.5) * S
                add("wall", (x - half, y0, 0), (x + half, c - dw / 2, H))
                add("wall", (x - half, c + dw / 2, 0), (x + half, y1, H))
                add("wall", (x - half, c - dw / 2, dh), (x + half, c + dw / 2, H))
            else:
                add("wall", (x - half, y0, 0), (x + half, y1, H))
    # walls along y = j*S (spanning x), between the x-walls
    for j in range(ny + 1):
        y = j * S
        for i in range(nx):
            x0, x1 = i * S + half, (i + 1) * S - half
            if 0 < j < ny:
                c = (i + 0.5) * S
                add("wall", (x0, y - half, 0), (c - dw / 2, y + half, H))
                add("wall", (c + dw / 2, y - half, 0), (x1, y + half, H))
                add("wall", (c - dw / 2, y - half, dh), (c + dw / 2, y + half, H))
            else:
                add("wall", (x0, y - half, 0), (x1, y + half, H))
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=ball_subdivisions)
    for i in range(nx):
        for j in range(ny):
            x0, y0 = i * S + half, j * S + half
            x1, y1 = (i + 1) * S - half, (j + 1) * S - half
            add("floor", (x0, y0, -0.1), (x1, y1, 0.0))
            add("ceiling", (x0, y0, H), (x1, y1, H + 0.1))
            for _ in range(furniture):
                w, d, hgt = rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.9), rng.uniform(0.4, 1.4)
                # keep the middle cross (the walkway between the doors) free
                qx = rng.choice([-1, 1]) * rng.uniform(0.3 * S, 0.42 * S - w / 2)
                qy = rng.choice([-1, 1]) * rng.uniform(0.3 * S, 0.42 * S - d / 2)
                cx, cy = (i + 0.5) * S + qx, (j + 0.5) * S + qy
                add("furniture", (cx - w / 2, cy - d / 2, 0.0), (cx + w / 2, cy + d / 2, hgt))
            r = 0.35
            cx = (i + 0.5) * S + rng.choice([-1, 1]) * 0.3 * S
            cy = (j + 0.5) * S + rng.choice([-1, 1]) * 0.3 * S
            parts.append(("ball", np.asarray(ball.vertices) * r + (cx, cy, r), np.asarray(ball.faces)))
    names = ["wall", "floor", "ceiling", "furniture", "ball"]
    verts, faces, geom = [], [], []
    off = 0
    for name, v, f in parts:
        verts.append(v)
        faces.append(f + off)
        geom.append(np.full(len(f), names.index(name), np.int32))
        off += len(v)
    scene = Scene(np.concatenate(verts), np.concatenate(faces), np.concatenate(geom), names)
    # cells: one per room, meeting at the wall centre planes (outer ones reach the outer wall faces)
    boxes = []
    for i in range(nx):
        for j in range(ny):
            lo = [i * S - (half if i == 0 else 0), j * S - (half if j == 0 else 0), -0.1]
            hi = [(i + 1) * S + (half if i == nx - 1 else 0), (j + 1) * S + (half if j == ny - 1 else 0), H + 0.1]
            boxes.append(lo + hi)
    pc, pp = [], []
    for i in range(1, nx):
        for j in range(ny):
            x, c = i * S, (j + 0.5) * S
            pc.append(((i - 1) * ny + j, i * ny + j))
            pp.append([(x, c - dw / 2, 0), (x, c + dw / 2, 0), (x, c + dw / 2, dh), (x, c - dw / 2, dh)])
    for j in range(1, ny):
        for i in range(nx):
            y, c = j * S, (i + 0.5) * S
            pc.append((i * ny + j - 1, i * ny + j))
            pp.append([(c - dw / 2, y, 0), (c + dw / 2, y, 0), (c + dw / 2, y, dh), (c - dw / 2, y, dh)])
    scene.cells = Cells(np.array(boxes, float), np.array(pc, np.int64).reshape(-1, 2),
                        np.array(pp, float).reshape(-1, 4, 3))
    path = []
    for i in range(nx):
        js = range(ny) if i % 2 == 0 else range(ny - 1, -1, -1)
        for j in js:
            path.append(((i + 0.5) * S, (j + 0.5) * S, 1.6))
    scene.camera_path = np.array(path)
    first = scene.camera_path[0]
    target = scene.camera_path[1] if len(path) > 1 else first + (1, 0, 0)
    scene.default_view = {"eye": tuple(first - 0.3 * (target - first)), "target": tuple(target), "up": (0, 0, 1),
                          "fov": 70.0}
    return scene


def carrier(objects=2000, subdivisions=2, world=2000.0, seed=0):
    """The lecture's "is the aircraft carrier on screen?": many objects over a wide sea, most off screen.

    ``objects`` icospheres (320 triangles each at ``subdivisions=2``) of radius 2-10 scattered over a
    ``world`` x ``world`` square at heights 0-50, each its own geometry; the default view looks along the
    sea from its centre with a 20 degree field of view, so only a few percent of the objects are in it.
    """
    objects = check_int("objects", objects, 1, 1_000_000)
    subdivisions = check_int("subdivisions", subdivisions, 0, 4)
    world = check_float("world", world, 1e-6)
    rng = np.random.default_rng(seed)
    v, f = _icosphere(subdivisions)
    centres = np.column_stack([rng.uniform(0, world, objects), rng.uniform(0, world, objects),
                               rng.uniform(0, 0.025 * world, objects)])
    radius = rng.uniform(0.001, 0.005, objects) * world
    verts = (v[None, :, :] * radius[:, None, None] + centres[:, None, :]).reshape(-1, 3)
    faces = (f[None, :, :] + len(v) * np.arange(objects)[:, None, None]).reshape(-1, 3)
    geom = np.repeat(np.arange(objects, dtype=np.int32), len(f))
    s = Scene(verts, faces, geom, [f"ship_{i}" for i in range(objects)])
    s.default_view = {"eye": (0.5 * world, 0.5 * world, 0.02 * world), "target": (world, 0.55 * world, 0.01 * world),
                      "fov": 20.0}
    return s


def spheres(count=24, seed=0):
    """A scene of analytic spheres only (no triangles): a ground sphere of radius 100 and, on it, a
    large glass-like sphere, a mirror-like one, a matte one and ``count`` small spheres in a ring.
    Geometry ids: 0 ground, 1-3 the large spheres, 4 the small ones. z up, with a ``default_view``."""
    count = check_int("count", count, 0, 1_000_000)
    rng = np.random.default_rng(seed)
    ang = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False) + rng.uniform(0, 0.2, count)
    small = rng.uniform(0.12, 0.25, count)
    ring = np.column_stack([2.6 * np.cos(ang), 2.6 * np.sin(ang), small])
    centers = np.concatenate([[(0.0, 0.0, -100.0), (-1.1, 0.0, 0.8), (1.1, 0.4, 0.9), (0.0, 1.6, 0.5)], ring])
    radii = np.concatenate([[100.0, 0.8, 0.9, 0.5], small])
    geom = np.concatenate([[0, 1, 2, 3], np.full(count, 4)]).astype(np.int32)
    s = Scene(spheres=(centers, radii, geom), names=["ground", "glass_ball", "mirror_ball", "matte_ball", "marbles"])
    s.up = (0.0, 0.0, 1.0)
    s.default_view = {"eye": (0.4, -6.5, 2.6), "target": (0.0, 0.3, 0.6), "fov": 45.0}
    return s


#: The parts of :func:`figure`: ``(name, parent, joint offset in the parent's frame, rotation
#: (axis, degrees) at the joint, centre and radii of the part's ellipsoid in its own frame)``; metres, y up.
FIGURE_PARTS = (
    ("pelvis", None, (0.0, 1.0, 0.0), ("y", 0.0), (0.0, 0.0, 0.0), (0.17, 0.10, 0.11)),
    ("torso", "pelvis", (0.0, 0.08, 0.0), ("x", 5.0), (0.0, 0.25, 0.0), (0.19, 0.27, 0.12)),
    ("head", "torso", (0.0, 0.55, 0.0), ("y", 20.0), (0.0, 0.12, 0.01), (0.10, 0.13, 0.11)),
    ("upper_arm_l", "torso", (0.24, 0.47, 0.0), ("z", 25.0), (0.0, -0.15, 0.0), (0.05, 0.16, 0.05)),
    ("forearm_l", "upper_arm_l", (0.0, -0.31, 0.0), ("x", -50.0), (0.0, -0.13, 0.0), (0.04, 0.14, 0.04)),
    ("hand_l", "forearm_l", (0.0, -0.27, 0.0), ("y", 30.0), (0.0, -0.07, 0.0), (0.03, 0.08, 0.045)),
    ("upper_arm_r", "torso", (-0.24, 0.47, 0.0), ("z", -15.0), (0.0, -0.15, 0.0), (0.05, 0.16, 0.05)),
    ("forearm_r", "upper_arm_r", (0.0, -0.31, 0.0), ("x", -20.0), (0.0, -0.13, 0.0), (0.04, 0.14, 0.04)),
    ("hand_r", "forearm_r", (0.0, -0.27, 0.0), ("y", -30.0), (0.0, -0.07, 0.0), (0.03, 0.08, 0.045)),
    ("thigh_l", "pelvis", (0.09, -0.05, 0.0), ("x", -25.0), (0.0, -0.22, 0.0), (0.08, 0.23, 0.08)),
    ("shin_l", "thigh_l", (0.0, -0.45, 0.0), ("x", 35.0), (0.0, -0.21, 0.0), (0.055, 0.22, 0.055)),
    ("foot_l", "shin_l", (0.0, -0.43, 0.0), ("x", -10.0), (0.0, -0.03, 0.07), (0.05, 0.035, 0.12)),
    ("thigh_r", "pelvis", (-0.09, -0.05, 0.0), ("x", 15.0), (0.0, -0.22, 0.0), (0.08, 0.23, 0.08)),
    ("shin_r", "thigh_r", (0.0, -0.45, 0.0), ("x", 10.0), (0.0, -0.21, 0.0), (0.055, 0.22, 0.055)),
    ("foot_r", "shin_r", (0.0, -0.43, 0.0), ("x", -25.0), (0.0, -0.03, 0.07), (0.05, 0.035, 0.12)),
)


def figure(subdivisions=3, path=None):
    """The lecture's articulated human figure (slides 7-8) as a node graph: pelvis, torso, head, upper
    arms, forearms, hands, thighs, shins and feet (:data:`FIGURE_PARTS`), each an ellipsoid
    (icosphere of ``subdivisions``: ``20 * 4**subdivisions`` triangles per part) in its own frame,
    placed by its node's transform relative to its parent (arms and legs posed at the joints).

    Built as a ``trimesh.Scene`` graph and read back like a model file, so the scene carries its
    :class:`~spacetrees.scene.Hierarchy` (``build(scene, "bvh", hierarchy="model")`` follows it).

    Parameters
    ----------
    subdivisions : int
        Icosphere level per part (0-6).
    path : str or os.PathLike, optional
        Also write the node graph there (``.glb``/``.gltf``: glTF, through trimesh's exporter).

    Returns
    -------
    Scene
        ``15 * 20 * 4**subdivisions`` triangles, one geometry per part, y up.

    Examples
    --------
    >>> import spacetrees as st
    >>> fig = st.demo_scene("figure", subdivisions=1)
    >>> fig.n_triangles, fig.hierarchy.names[:4]
    (1200, ['world', 'pelvis', 'torso', 'thigh_l'])
    """
    import trimesh

    subdivisions = check_int("subdivisions", subdivisions, 0, 6)
    tscene = trimesh.Scene()
    for name, parent, offset, (axis, degrees), centre, radii in FIGURE_PARTS:
        part = trimesh.creation.icosphere(subdivisions=subdivisions)
        part.vertices = part.vertices * np.asarray(radii) + np.asarray(centre)
        turn = trimesh.transformations.rotation_matrix(np.radians(degrees), {"x": [1, 0, 0], "y": [0, 1, 0],
                                                                             "z": [0, 0, 1]}[axis])
        local = trimesh.transformations.translation_matrix(offset) @ turn
        tscene.add_geometry(part, node_name=name, geom_name=name, parent_node_name=parent, transform=local)
    if path is not None:
        import os

        tscene.export(os.fspath(path))
    s = Scene.from_trimesh(tscene)
    s.up = (0.0, 1.0, 0.0)
    s.default_view = {"eye": (1.2, 1.3, 3.2), "target": (0.0, 0.9, 0.0), "fov": 40.0, "up": (0.0, 1.0, 0.0)}
    return s


_SCENES = {"stadium": stadium, "uniform": uniform, "sphere": sphere, "soup": soup, "cornell": cornell,
           "building": building, "carrier": carrier, "figure": figure, "spheres": spheres}


def demo_scenes():
    """Names of the built-in scenes."""
    return list(_SCENES)


def demo_scene(name, **params):
    """A built-in procedural scene by name (see :func:`demo_scenes`).

    Parameters
    ----------
    name : str
        One of :func:`demo_scenes`.
    **params
        The scene's own parameters (e.g. ``triangles`` for ``stadium`` and ``sphere``).

    Returns
    -------
    Scene

    Examples
    --------
    >>> import spacetrees as st
    >>> st.demo_scene("sphere", triangles=20000).n_triangles
    20480
    >>> "stadium" in st.demo_scenes()
    True
    """
    if name not in _SCENES:
        raise ValueError(f"unknown demo scene {name!r}; valid names: {', '.join(_SCENES)}")
    return _SCENES[name](**params)
