"""``python -m uuv_dash``: the command line (``uuv_dash.cli``)."""

import sys

from uuv_dash.cli import main

sys.exit(main())
