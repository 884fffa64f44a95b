"""``python -m pdckd.report``: the same as ``pdckd-report``."""

import sys

from .cli import main

sys.exit(main())
