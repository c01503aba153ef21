"""spacetrees: spatial data structures for ray tracing, rendering and geometric queries.

Quick start::

    import spacetrees as st
    scene = st.demo_scene("stadium")
    accel = st.build(scene, "bvh")
    origins, directions = st.Camera.default_for(scene).rays()
    hits = accel.intersect(origins, directions)
"""

from .accel import AllHits, Accelerator, Hits, RayStats, build, load_structure, structures
from .camera import Camera
from .demo import demo_scene, demo_scenes
from .scene import Scene, load
from .bsp import BSPTree  # noqa: E402  (a broken bsp or painter package must fail loudly here)
from .painter import paint  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Accelerator", "AllHits", "Camera", "Hits", "RayStats", "Scene", "build", "demo_scene",
    "demo_scenes", "load", "load_structure", "structures", "__version__",
]
