"""The front door of the key=value benchmark scripts: ``--help`` prints the script's usage (its
docstring) and every option with its default; bad input is one line on stderr, exit code 2, as
``zsrl`` does."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from zsrl_bench.cli.help import option_lines
from zsrl_bench.core.errors import UserError


def usage(doc: str, config_cls: type) -> str:
    """The script's docstring, then each option with its default and help, as ``zsrl --help``
    prints them."""
    return "\n".join([doc.strip(), "", "options (default):", *option_lines(config_cls)])


def run_script(main: Callable[[list[str]], Any], config_cls: type, doc: str | None,
               argv: list[str] | None = None) -> int:
    """``main(argv)`` with ``--help`` and one-line errors; the exit code."""
    args = sys.argv[1:] if argv is None else argv
    name = sys.argv[0].rsplit("/", 1)[-1] if sys.argv and sys.argv[0] else "benchmark"
    if any(a in ("-h", "--help", "help") for a in args):
        print(usage(doc or "", config_cls))
        return 0
    try:
        code = main(args)
    except UserError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    return int(code or 0)


class OneLineParser(argparse.ArgumentParser):
    """argparse for the ``--flag`` scripts, with a one-line error (no usage block)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (--help lists the options)\n")
