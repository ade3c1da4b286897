"""Train PPO on an orbit-env scenario: a thin shim over ``agents.train`` (see ``--help``)."""

import sys

from agents.train import main

if __name__ == "__main__":
    sys.exit(main())
