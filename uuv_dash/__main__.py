"""``python -m uuv_dash``: the headless command line."""

import os
import sys

# The QPs are small (at most a few hundred variables): a threaded BLAS only adds hand-off
# latency, and under load its threads can stall a step by milliseconds. Set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from uuv_dash.cli import main

sys.exit(main())
