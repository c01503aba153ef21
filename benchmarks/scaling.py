"""The O(log n) claim (slide 8): build time, memory and ns per ray of every structure against scene size.

The same study as ``spacetrees bench --scaling`` (:mod:`spacetrees.bench.scaling`), with the same
options: scenes of one family at growing tessellation (``--families torus,stadium``; ``--sizes``, default
1k to 10M triangles), 256x256 camera rays and 65,536 random rays (the same rays at every size), closest
hit with 1 thread and with ``--threads``, medians of ``--repeats``; fitted build exponents (``n^a``
against ``n log n``) and per-ray models (``a*log(n)+b``, ``c*n^(1/3)+d``, ``k*n^e``). Writes
``OUT/scaling.json`` and ``OUT/scaling.png`` and prints the tables.

Usage::

    python benchmarks/scaling.py --out scaling-results                     # torus, 1k to 10M
    python benchmarks/scaling.py --families stadium --sizes 1e3,1e4,1e5,1e6 --out stadium-results
    python benchmarks/scaling.py --quick --out quick                        # up to 100k, a few minutes
"""

from __future__ import annotations

import argparse
import sys

from spacetrees.bench.command import add_arguments
from spacetrees.bench.scaling import main_from_args


def main(argv=None):
    parser = argparse.ArgumentParser(prog="benchmarks/scaling.py", description=__doc__.splitlines()[0])
    add_arguments(parser)
    parser.set_defaults(out="scaling-results")
    args = parser.parse_args(argv)
    args.scaling = True
    return main_from_args(args)


if __name__ == "__main__":
    sys.exit(main())
