"""Time to write the figures and the GIF of formation demo, from a source tree: the section of
``formation bench`` in training/benchmarks/figures_bench.py, run on its own.

    python benchmarks/figures_bench.py --help
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a source tree

from training.benchmarks.figures_bench import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
