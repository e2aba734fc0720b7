"""``python -m fuzzyctl ...``: the ``fuzzyctl`` command."""

import sys

from fuzzyctl.cli import main

sys.exit(main())
