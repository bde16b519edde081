"""Run every benchmark from a source tree: the same as ``formation bench`` (training/bench.py,
whose sections are the modules of training/benchmarks/).

    python benchmarks/run_all.py [--quick] [--json FILE] [--doc docs/performance.md] \
        [--only SECTIONS]

Not part of the test run. Prints the machine and package versions and the result
tables; ``--doc`` rewrites the results block of docs/performance.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a source tree

from training.bench import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
