"""The ``zsrl`` command line: the top layer, calling launch, training and data commands."""

from zsrl_bench.cli.app import main

__all__ = ["main"]
