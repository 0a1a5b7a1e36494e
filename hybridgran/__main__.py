"""``python -m hybridgran``: the command line."""

import sys

from hybridgran.cli import main

sys.exit(main())
