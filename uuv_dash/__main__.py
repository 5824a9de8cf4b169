"""``python -m uuv_dash``: the command line (``uuv_dash.cli``)."""

import sys

if sys.argv[1:2] in (["sweep"], ["tune"], ["robust"], ["calibrate"]) \
        and not any("dask" in a or "scheduler" in a for a in sys.argv):
    # A command that runs the local pool: its fork server warms (imports the simulator, loads
    # the kernels) while this process imports the command line, before the first run is due.
    # (A look at the words only: a wrong guess costs a background second of CPU, no more.)
    from uuv_dash.studies.batch import prestart

    prestart()

from uuv_dash.cli import main

sys.exit(main())
