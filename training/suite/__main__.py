"""``python -m training.suite``: the suite's command line (:mod:`training.suite.cli`)."""

import sys

from training.suite.cli import main

sys.exit(main())
