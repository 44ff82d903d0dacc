"""Rewrite tests/slow_tests.txt, the tests `make test-fast` leaves out, from a measured run.

    .venv/bin/python -m pytest -q -p no:cacheprovider --durations=0 > /tmp/durations.log
    .venv/bin/python scripts/slow_tests.py /tmp/durations.log [--over 1.0]

A test is slow when its setup, call and teardown together took more than ``--over`` seconds
(default 1.0) in that run. Module fixtures are charged to the first test that uses them, so
the fast tier's own time is what to check after a rewrite (`make test-fast` prints it).
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
from pathlib import Path

from zsrl_bench.core.atomic import write_text

LIST = Path(__file__).resolve().parents[1] / "tests" / "slow_tests.txt"
_DURATION = re.compile(r"\s*([\d.]+)s (?:call|setup|teardown)\s+(tests/\S+)")
HEADER = ("# Tests over {over:g} s in a measured full run (scripts/slow_tests.py writes this "
          "file); `make test-fast` skips them,\n# `make test` (CI) runs everything.\n")


def measured(log: str) -> dict[str, float]:
    """{test node id: seconds} summed over setup, call and teardown."""
    seconds: collections.Counter[str] = collections.Counter()
    for line in log.splitlines():
        found = _DURATION.match(line)
        if found:
            seconds[found.group(2)] += float(found.group(1))
    return dict(seconds)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path, help="output of pytest --durations=0")
    parser.add_argument("--over", type=float, default=1.0, help="seconds (default 1.0)")
    parser.add_argument("--out", type=Path, default=LIST, help=f"the list (default {LIST})")
    args = parser.parse_args(argv)
    if not args.log.is_file():
        parser.error(f"{args.log}: no such file; write it with pytest --durations=0")
    seconds = measured(args.log.read_text())
    if not seconds:
        parser.error(f"{args.log}: no durations in it; run pytest with --durations=0")
    slow = sorted(node for node, s in seconds.items() if s > args.over)
    write_text(args.out, HEADER.format(over=args.over) + "".join(f"{node}\n" for node in slow))
    print(f"{len(slow)} of {len(seconds)} tests over {args.over:g} s -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
