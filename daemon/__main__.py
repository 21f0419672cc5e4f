"""``python -m foveate.daemon`` runs the command line."""

import sys

from foveate.daemon.cli.main import main

sys.exit(main())
