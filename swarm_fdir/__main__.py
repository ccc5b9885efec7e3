"""``python -m swarm_fdir ARGS`` is ``fdir ARGS`` (the launcher starts its children this way)."""

import sys

from swarm_fdir.app.cli import main

sys.exit(main())
