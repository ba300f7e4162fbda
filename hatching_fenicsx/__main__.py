"""``python -m hatching_fenicsx``: the ``hatching`` command line."""

import sys

from .cli import main

sys.exit(main())
