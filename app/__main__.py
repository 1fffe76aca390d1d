"""``python -m platoon_smo``: the console script."""

import sys

from platoon_smo.cli import main

if __name__ == "__main__":  # not when a spawned process re-imports it (platoon-smo report --jobs 2)
    sys.exit(main())
