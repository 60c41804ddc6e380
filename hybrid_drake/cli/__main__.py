"""``python -m hybrid_drake.cli``: the command line (``hybrid_drake.cli.main``)."""

import sys

from hybrid_drake.cli import main

sys.exit(main())
