"""The progress lines of a local launch: one per running cell, every ``progress_every=`` seconds
(in place on a terminal)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from zsrl_bench.launch.grid import Cell
from zsrl_bench.records.runs import RunRecord


def progress_line(cell: Cell) -> str:
    """One cell's progress: state, step/total, updates/s and ETA from its progress.json."""
    progress = RunRecord(cell.run_dir).read_progress()
    step, steps = int(progress.get("step") or 0), cell.config.steps
    rate = float(progress.get("updates_per_s") or 0.0)
    if not progress:
        return f"{cell.label()}: starting (log: {cell.run_dir / 'train.log'})"
    eta = f", ETA {_duration((steps - step) / rate)}" if rate > 0 and step < steps else ""
    return (f"{cell.label()}: running {min(step, steps)}/{steps} "
            f"({100 * min(step, steps) / max(steps, 1):.0f}%), {rate:.1f} upd/s{eta}")


def _duration(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


class ProgressBoard:
    """Every ``every`` seconds, one line per running cell: rewritten in place on a terminal
    (``live``), printed as plain lines otherwise (a log)."""

    def __init__(self, say: Callable[[str], None], every: float, live: bool) -> None:
        self.say, self.every, self.live = say, every, live
        self.running: dict[Path, Cell] = {}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.shown = 0
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> ProgressBoard:
        if self.every > 0:
            self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()

    def started(self, cell: Cell) -> None:
        with self.lock:
            self.running[cell.run_dir] = cell

    def finished(self, cell: Cell) -> None:
        with self.lock:
            self.running.pop(cell.run_dir, None)
        self.shown = 0  # the next board starts below the finished cell's line

    def _loop(self) -> None:
        while not self.stop.wait(self.every):
            with self.lock:
                lines = [progress_line(cell) for cell in self.running.values()]
            if not lines:
                continue
            if self.live:  # move up over the previous board and clear each line
                prefix = f"\x1b[{self.shown}F" if self.shown else ""
                self.say(prefix + "\n".join(f"\x1b[2K{line}" for line in lines))
                self.shown = len(lines)
            else:
                for line in lines:
                    self.say(f"[progress] {line}")
