"""`hetpg-reproduce` from a checkout: see hetpg/commands/reproduce.py (`python scripts/reproduce.py --help`)."""

import sys

from hetpg.commands.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
