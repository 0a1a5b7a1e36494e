"""``python -m hybridgran.cli``: the command line."""

import sys

from hybridgran.cli import main

sys.exit(main())
