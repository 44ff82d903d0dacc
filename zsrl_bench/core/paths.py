"""Where datasets and runs live: explicit argument > environment variable > repo default."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from zsrl_bench.core.config import option

_REPO = Path(__file__).resolve().parents[2]


def _default(folder: str) -> Path:
    # In a checkout the roots sit beside the package; for a non-editable install use the cwd.
    here = _REPO / folder
    return here if here.is_dir() else Path.cwd() / folder


def data_root(explicit: str | os.PathLike | None = None) -> Path:
    """The dataset root: ``data_root=`` > ``$ZSRL_DATA`` > ``<repo>/datasets``."""
    if explicit:
        return Path(explicit).expanduser()
    env = os.environ.get("ZSRL_DATA")
    return Path(env).expanduser() if env else _default("datasets")


def results_root(explicit: str | os.PathLike | None = None) -> Path:
    """The runs root: ``results_root=`` > ``$ZSRL_RESULTS`` > ``<repo>/results``."""
    if explicit:
        return Path(explicit).expanduser()
    env = os.environ.get("ZSRL_RESULTS")
    return Path(env).expanduser() if env else _default("results")


def dataset_dir(root: Path, source: str, domain: str, dataset: str) -> Path:
    """``<root>/<source>/<domain>/<dataset>``: ``source`` is ``exorl`` or ``local``."""
    return root / source / domain / dataset


def data_root_option() -> Any:
    """The ``data_root`` option every command that reads datasets has."""
    return option(None, "datasets folder; default: $ZSRL_DATA or <repo>/datasets")


def results_root_option() -> Any:
    """The ``results_root`` option every command that reads or writes runs has."""
    return option(None, "results folder; default: $ZSRL_RESULTS or <repo>/results")
