"""Print the configuration key reference (``python -m foveate.daemon.config > docs/config.md``)."""

import sys

from foveate.daemon.config.schema import reference_markdown

sys.stdout.write(reference_markdown())
