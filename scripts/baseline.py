"""`hetpg-baseline` from a checkout: see hetpg/commands/baseline.py
(`python scripts/baseline.py --help`)."""

import sys

from hetpg.commands.baseline import main

if __name__ == "__main__":
    sys.exit(main())
