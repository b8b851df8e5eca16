"""``python -m vbes``: the ``vbes`` command."""

import sys

from vbes.cli import main

sys.exit(main())
