"""`hetpg-render` from a checkout: see hetpg/commands/render.py (`python scripts/render.py --help`)."""

import sys

from hetpg.commands.render import main

if __name__ == "__main__":
    sys.exit(main())
