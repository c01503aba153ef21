"""Triangle scenes: construction, validation and mesh loading (through trimesh)."""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from ._validate import as_float_array


class Scene:
    """An indexed triangle mesh, the input of every structure.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions, finite, any float (or integer) dtype.
    faces : (m, 3) int
        Vertex indices per triangle, each in ``[0, n)``.
    geom : (m,) int, optional
        Geometry (object) id per triangle, e.g. the part of a multi-object OBJ or glTF file.
        Defaults to zeros.
    names : sequence of str, optional
        Name of each geometry id.
    up : (3,) float, optional
        The scene's up axis, used by :meth:`Camera.default_for` and the default lights (``None``: z).
    default_view : dict, optional
        A view that frames the scene: ``{"eye": (3,), "target": (3,), "fov": degrees}`` and optionally
        ``"up"`` (built-in scenes carry one).
    cells : spacetrees.painter.Cells, optional
        Cells and portals of an indoor scene, for portal culling when painting.
    camera_path : (k, 3) float, optional
        Points a fly-through walks along.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    geom : (m,) int32
    names : list of str
    up, default_view, cells, camera_path
        As given (``None`` when not), settable.

    Raises
    ------
    ValueError, TypeError
        Naming ``vertices``, ``faces`` or ``geom`` and what was expected.

    Examples
    --------
    >>> import numpy as np
    >>> import spacetrees as st
    >>> scene = st.Scene([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> scene.n_triangles, scene.bounds.tolist()
    (1, [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    """

    #: The model file's node graph (:class:`Hierarchy`), set by :meth:`from_trimesh` for a
    #: ``trimesh.Scene`` (glTF nodes, OBJ objects/groups); ``None`` otherwise.
    hierarchy = None

    def __init__(self, vertices, faces, geom=None, names=None, *, up=None, default_view=None, cells=None,
                 camera_path=None):
        v = as_float_array(vertices, "vertices")
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must have shape (n, 3), got {v.shape}")
        f = np.asarray(faces)
        if f.size == 0:
            f = f.reshape(0, 3).astype(np.int64) if f.dtype.kind in "iuf" else np.zeros((0, 3), np.int64)
        if f.dtype.kind == "f":
            if not np.all(np.isfinite(f)) or not np.all(f == np.round(f)):
                raise TypeError("faces must be an integer array of shape (m, 3)")
            f = f.astype(np.int64)
        if f.dtype.kind not in "iu":
            raise TypeError(f"faces must be an integer array of shape (m, 3), got dtype {f.dtype}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
        f = f.astype(np.int64)
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(
                f"faces index out of range: indices must lie in [0, {len(v)}), "
                f"got min {f.min()} and max {f.max()}"
            )
        if geom is None:
            g = np.zeros(len(f), np.int32)
        else:
            g = np.asarray(geom)
            if g.dtype.kind not in "iu" or g.shape != (len(f),):
                raise ValueError(f"geom must be an integer array of shape ({len(f)},), got {g.shape} {g.dtype}")
            g = g.astype(np.int32)
        self.vertices = v
        self.faces = np.ascontiguousarray(f)
        self.geom = g
        n_geom = int(g.max()) + 1 if g.size else 1
        self.names = list(names) if names is not None else [f"geometry_{i}" for i in range(n_geom)]
        self.up = None if up is None else tuple(float(x) for x in as_float_array(up, "up").reshape(3))
        self.default_view = default_view
        self.cells = cells
        self.camera_path = None if camera_path is None else as_float_array(camera_path, "camera_path", last_dim=3)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_trimesh(cls, mesh):
        """Build a scene from a ``trimesh.Trimesh`` or a ``trimesh.Scene`` (one geometry id per part)."""
        import trimesh

        if isinstance(mesh, trimesh.Trimesh):
            return cls(mesh.vertices, mesh.faces)
        if isinstance(mesh, trimesh.Scene):
            verts, faces, geom, names = [], [], [], []
            offset = 0
            for gid, node in enumerate(mesh.graph.nodes_geometry):
                transform, geom_name = mesh.graph[node]
                part = mesh.geometry[geom_name]
                if not isinstance(part, trimesh.Trimesh) or len(part.faces) == 0:
                    continue
                v = trimesh.transformations.transform_points(part.vertices, transform)
                verts.append(v)
                faces.append(part.faces + offset)
                geom.append(np.full(len(part.faces), len(names), np.int32))
                names.append(str(node))
                offset += len(v)
            if not verts:
                return cls(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
            scene = cls(np.concatenate(verts), np.concatenate(faces), np.concatenate(geom), names)
            scene.hierarchy = Hierarchy.from_trimesh(mesh, names)
            return scene
        raise TypeError(f"mesh must be a trimesh.Trimesh or trimesh.Scene, got {type(mesh).__name__}")

    # ------------------------------------------------------------------ properties
    @property
    def n_triangles(self):
        return len(self.faces)

    def __len__(self):
        return len(self.faces)

    @property
    def triangles(self):
        """(m, 3, 3) float64 vertex positions of each triangle."""
        return self.vertices[self.faces]

    @property
    def bounds(self):
        """(2, 3) float64 lower and upper corner of the used vertices (zeros when empty)."""
        if len(self.faces) == 0:
            return np.zeros((2, 3))
        used = self.vertices[self.faces.reshape(-1)]
        return np.stack([used.min(axis=0), used.max(axis=0)])

    def normals(self):
        """(m, 3) float64 unit geometric normals (zeros for degenerate triangles)."""
        tri = self.triangles
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1)
        out = np.zeros_like(n)
        ok = length > 0
        out[ok] = n[ok] / length[ok, None]
        return out

    def __repr__(self):
        return f"Scene({len(self.vertices)} vertices, {len(self.faces)} triangles, {len(self.names)} geometries)"


class Hierarchy(NamedTuple):
    """The node graph of a model file: glTF nodes with their transforms, or the objects/groups of an
    OBJ file under one root (slides 7-8 of the lecture: the model's own hierarchy, e.g. a human figure's
    torso, arms, forearms and hands). ``k`` nodes, parents before children.

    Attributes
    ----------
    names : list of str
        Node names (``k``); node 0 is the root (trimesh's base frame, e.g. ``"world"``).
    parent : (k,) int64
        Parent node of each node, ``-1`` for the root.
    local : (k, 4, 4) float64
        Transform of each node relative to its parent.
    world : (k, 4, 4) float64
        Transform of each node to the scene's frame (the vertices of the scene are already in it).
    geom_node : (g,) int64
        Node of each geometry id of the scene (``scene.geom``).
    """

    names: list
    parent: np.ndarray
    local: np.ndarray
    world: np.ndarray
    geom_node: np.ndarray

    @classmethod
    def from_trimesh(cls, tscene, geom_names):
        """The graph of a ``trimesh.Scene`` whose geometry nodes ``geom_names`` became geometry ids
        ``0, 1, ...`` (see :meth:`Scene.from_trimesh`)."""
        graph = tscene.graph
        children = graph.transforms.children
        root = graph.base_frame
        names, parent = [root], [-1]
        k = 0
        while k < len(names):  # breadth first, in the file's order of children
            for child in children.get(names[k], []):
                names.append(child)
                parent.append(k)
            k += 1
        index = {str(n): i for i, n in enumerate(names)}
        world = np.stack([np.asarray(graph.get(n)[0], np.float64) for n in names])
        local = world.copy()
        for i in range(1, len(names)):
            local[i] = np.linalg.solve(world[parent[i]], world[i])
        geom_node = np.array([index[str(n)] for n in geom_names], np.int64)
        return cls([str(n) for n in names], np.array(parent, np.int64), local, world, geom_node)


def load(path):
    """Read a mesh file into a :class:`Scene` (OBJ, PLY, STL, OFF, glTF/GLB, ... through trimesh).

    Files with several objects (OBJ groups, glTF nodes) keep a per-triangle geometry id. The scene's
    ``up`` attribute is set to the format's customary up axis (z for STL, y otherwise), which
    :meth:`Camera.default_for` uses.

    Parameters
    ----------
    path : str or os.PathLike

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    ValueError
        When trimesh cannot read it as triangles.
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"path {path!r} does not exist")
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:
        raise ValueError(f"cannot read {path!r} as a mesh: {exc}") from exc
    if isinstance(loaded, (trimesh.Trimesh, trimesh.Scene)):
        scene = Scene.from_trimesh(loaded)
        if scene.n_triangles == 0:
            raise ValueError(f"{path!r} holds no triangles")
        # the file formats' customary up axis, used by Camera.default_for: CAD formats (STL) are z-up;
        # OBJ/PLY/OFF scans and glTF (by its specification) are y-up
        scene.up = (0.0, 0.0, 1.0) if path.lower().endswith(".stl") else (0.0, 1.0, 0.0)
        return scene
    raise ValueError(f"{path!r} holds no triangles (trimesh read a {type(loaded).__name__})")
