"""Entry point for `python -m realm_sim`."""

import sys

from realm_sim.cli import main

sys.exit(main())
