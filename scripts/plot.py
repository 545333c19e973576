"""`hetpg-plot` from a checkout: see hetpg/commands/plot.py (`python scripts/plot.py --help`)."""

import sys

from hetpg.commands.plot import main

if __name__ == "__main__":
    sys.exit(main())
