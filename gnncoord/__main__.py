"""``python -m gnncoord`` is the ``gnncoord`` command."""

import sys

from .cli import main

sys.exit(main())
