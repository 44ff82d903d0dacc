"""The process pool of per-episode data work (relabelling, replaying): each worker builds its
own simulator once (``initializer``), then takes episode files."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def worker_pool(workers: int, initializer: Callable[..., None],
                initargs: tuple[Any, ...]) -> ProcessPoolExecutor:
    """At most ``workers`` processes (and no more than the machine's cores), forked where the
    platform can: they start at once and inherit nothing GL- or torch-threaded from the caller,
    which has not built a simulator yet."""
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=min(workers, os.cpu_count() or workers),
                               mp_context=multiprocessing.get_context(method),
                               initializer=initializer, initargs=initargs)
