"""The kernel layer: compiled building blocks shared by every structure, one idea per module.

* :mod:`.floats` — rounding error bounds (``gamma(n)``, Ize's slab scale, widening by a ray's slack).
* :mod:`.rays` — validation and set-up of ray batches; the per-ray prologue of every traversal.
* :mod:`.triangles` — the watertight ray/triangle test, triangle/box overlap, stored triangle arrays.
* :mod:`.volumes` — ray/bounding-volume tests (the conservative slab test).
* :mod:`.planes` — splitting a ray's interval at an axis-aligned plane.
* :mod:`.hits` — the tie rule, mailboxes, hit buffers, sorting and de-duplication, hit packaging.

A structure imports from this layer, from :mod:`spacetrees._config` / :mod:`spacetrees._validate` and
from itself only.
"""
