"""Live-tuning dashboard from a checkout: ``python app.py [--preset spiral] [--port 8080]``.

The same as ``python -m uuv_dash dash``; the code is ``uuv_dash.dashboard.app``.
"""

import sys

from uuv_dash.cli import main

if __name__ == "__main__":
    sys.exit(main(["dash", *sys.argv[1:]]))
