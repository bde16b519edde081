"""The ``formation`` command line."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="formation", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the scenario presets")
    args = parser.parse_args(argv)
    if args.command == "scenarios":
        from formation_env.presets import list_presets

        for name, desc in list_presets().items():
            print(f"{name:18s} {desc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
