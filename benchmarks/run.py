"""Run quadx's benchmarks and print one JSON object: ``python benchmarks/run.py [--quick] [NAME ...]``.

A thin wrapper of :func:`quadx.bench.run_benchmarks` (the same as ``quadx bench --json``).
"""

from __future__ import annotations

import argparse

from quadx.bench import run_benchmarks
from quadx.cli._common import print_json


def main() -> None:
    """Parse the arguments, run the benchmarks, print the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="benchmark names or prefixes (default: all)")
    parser.add_argument("--quick", action="store_true", help="smaller problems (a smoke test)")
    args = parser.parse_args()
    print_json(run_benchmarks(args.names or None, quick=args.quick, progress=True))


if __name__ == "__main__":
    main()
