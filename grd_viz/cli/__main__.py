"""``python -m grd_viz.cli``."""

import sys

from grd_viz.cli import main

sys.exit(main())
