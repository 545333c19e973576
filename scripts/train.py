"""`hetpg-train` from a checkout: see hetpg/commands/train.py (`python scripts/train.py --help`)."""

import sys

from hetpg.commands.train import main

if __name__ == "__main__":
    sys.exit(main())
