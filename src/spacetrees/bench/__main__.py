"""``python -m spacetrees.bench``: the same as ``spacetrees bench``."""

import sys

from .command import main

sys.exit(main())
