"""``python -m orbit_env``: the ``orbit-env`` command line."""

import sys

from orbit_env.cli import main

sys.exit(main())
