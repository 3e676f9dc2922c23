"""``python -m ipmd``: the command line of :mod:`ipmd.cli`."""

import sys

from .cli import main

sys.exit(main())
