"""``python -m platoon_smo``: the console script."""

import sys

from platoon_smo.cli import main

if __name__ == "__main__":  # the report's second lane is spawned: it re-imports this module without running it
    sys.exit(main())
