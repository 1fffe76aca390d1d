"""``python -m platoon_smo``: the console script."""

import sys

from platoon_smo.cli import main

sys.exit(main())
