"""``python -m uuv_dash``: the headless command line."""

import sys

from uuv_dash.cli import main

sys.exit(main())
