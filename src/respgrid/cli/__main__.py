"""``python -m respgrid.cli``: the command line."""

import sys

from respgrid.cli import main

sys.exit(main())
