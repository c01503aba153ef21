"""spacetrees: spatial data structures for ray tracing, rendering and geometric queries.

Quick start::

    import spacetrees as st
    scene = st.demo_scene("stadium")
    accel = st.build(scene, "bvh")
    origins, directions = st.Camera.default_for(scene).rays()
    hits = accel.intersect(origins, directions)

Examples
--------
>>> import spacetrees as st
>>> scene = st.demo_scene("cornell")
>>> accel = st.build(scene, "bvh")
>>> origins, directions = st.Camera.default_for(scene, 16, 16).rays()
>>> bool(accel.intersect(origins, directions).hit.all())  # inside a closed room
True
"""

from .accel import (
    RAY_QUERIES, STRUCTURES, AllHits, Accelerator, ClosestPoints, FrustumStats, Hits, RayStats, RefitStats, build,
    load_structure, structure_class, structures,
)
from ._dask import client as dask_client, ship, transfers
from .bsp import BSPTree
from .collide import Collider, Collision, Distance, collide, collide_many, distance, self_collide
from .camera import Camera
from .demo import demo_scene, demo_scenes
from .render import default_lights, render
from .scene import Hierarchy, Scene, load
from .painter import paint

__version__ = "0.1.0"

__all__ = [
    "Accelerator", "AllHits", "BSPTree", "Camera", "ClosestPoints", "Collision", "Distance", "FrustumStats", "Hierarchy",
    "Hits",
    "RAY_QUERIES", "RayStats", "RefitStats", "STRUCTURES", "Scene", "build", "collide", "collide_many", "dask_client",
    "default_lights", "demo_scene", "demo_scenes", "distance", "load", "load_structure", "paint", "render",
    "self_collide", "ship", "structure_class", "structures", "transfers", "__version__",
    "Collider",
]
