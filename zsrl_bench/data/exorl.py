"""The ExORL episode format: one compressed ``.npz`` per episode in ``<dataset>/buffer/``.

File name ``{%Y%m%dT%H%M%S}_{episode_idx}_{episode_len}.npz``; sorted order is chronological.
Keys, each with T+1 rows: ``observation`` [T+1, o] float32, ``action`` [T+1, a] float32 (row 0 a
zero dummy), ``reward`` [T+1, 1] float32 (row 0 is 0), ``discount`` [T+1, 1] float32,
``physics`` [T+1, p] float64 (``physics.get_state()``; row 0 after reset). Extra keys are ignored.

Transition t = 1..T is (observation[t-1], action[t], reward[t], observation[t]); its next-state
physics is physics[t] and its next action (for in-sample methods) is action[t+1].
"""

from __future__ import annotations

import datetime
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.core.errors import UserError

KEYS = ("observation", "action", "reward", "discount", "physics")
_NAME = re.compile(r"^(?P<stamp>\d{8}T\d{6})_(?P<idx>\d+)_(?P<len>\d+)\.npz$")


class DatasetError(UserError):
    """A dataset file or folder is missing or malformed; the message says which and what to do."""


def buffer_dir(dataset_path: Path) -> Path:
    return dataset_path / "buffer"


def episode_files(dataset_path: Path) -> list[Path]:
    """Sorted episode files of a dataset; a missing folder explains how to get data."""
    buffer = buffer_dir(dataset_path)
    files = sorted(buffer.glob("*.npz")) if buffer.is_dir() else []
    if not files:
        parts = dataset_path.parts
        domain, dataset = (parts[-2], parts[-1]) if len(parts) >= 2 else ("DOMAIN", "DATASET")
        source = parts[-3] if len(parts) >= 3 else ""
        if source.endswith("_replayed"):
            raise DatasetError(
                f"no dataset at {buffer} (no *.npz episodes); write it with `zsrl replay "
                f"source={source.removesuffix('_replayed')} domain={domain} dataset={dataset}`")
        raise DatasetError(
            f"no dataset at {buffer} (no *.npz episodes); create one with `zsrl collect "
            f"domain={domain} policy={dataset} data_root=...`, or place the official ExORL files "
            f"(unzipped {domain}/{dataset}/buffer/*.npz) at that path")
    return files


def episode_name(index: int, length: int, when: datetime.datetime | None = None) -> str:
    stamp = (when or datetime.datetime.now()).strftime("%Y%m%dT%H%M%S")
    return f"{stamp}_{index}_{length}.npz"


def episode_time(path: Path) -> datetime.datetime | None:
    """The time stamp encoded in an ExORL file name, or None for other names."""
    match = _NAME.match(path.name)
    return datetime.datetime.strptime(match["stamp"], "%Y%m%dT%H%M%S") if match else None


def next_episode_time(previous: datetime.datetime | None) -> datetime.datetime:
    """Now, to the second, or one second after ``previous`` when now is not later.

    Readers order episodes by sorted file name, as ExORL's loaders do, and within one second
    ``..._10_1000.npz`` sorts before ``..._9_1000.npz``; stamps that increase with every episode
    make that order the collection order, whatever the machine's speed (so a collected dataset's
    rows, and every run on it, do not depend on how many episodes fitted in a second)."""
    when = datetime.datetime.now().replace(microsecond=0)
    if previous is not None and when <= previous:
        when = previous + datetime.timedelta(seconds=1)
    return when


def episode_index(path: Path) -> int | None:
    """The episode index encoded in an ExORL file name, or None for other names."""
    match = _NAME.match(path.name)
    return int(match["idx"]) if match else None


def read_episode(path: Path, keys: tuple[str, ...] = KEYS) -> dict[str, np.ndarray]:
    """Load ``keys`` of one episode; a truncated or corrupt file names itself and stops."""
    try:
        with np.load(path) as npz:
            missing = [k for k in keys if k not in npz.files]
            if missing:
                raise DatasetError(f"{path}: missing key(s) {missing}; an ExORL episode has "
                                   f"{list(KEYS)}")
            episode = {k: npz[k] for k in keys}
    except DatasetError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as err:
        raise DatasetError(f"corrupt or truncated episode file {path} ({type(err).__name__}: "
                           f"{err}); delete it, or re-download/re-collect it") from err
    rows = {k: len(v) for k, v in episode.items()}
    if len(set(rows.values())) != 1:
        raise DatasetError(f"{path}: keys have different row counts {rows}; expected T+1 each")
    return episode


def episode_rows(path: Path) -> int:
    """The row count (T+1) of an episode file, read from its observation array's header only
    (no decompression of the arrays); a damaged file falls back to :func:`read_episode`, whose
    error names it."""
    try:
        with zipfile.ZipFile(path) as archive, archive.open("observation.npy") as member:
            version = np.lib.format.read_magic(member)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape = read_header(member)[0]
        return int(shape[0])
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError):
        return len(read_episode(path)["observation"])


def write_episode(path: Path, episode: dict[str, np.ndarray]) -> None:
    """Write one episode with ``np.savez_compressed`` atomically (temp file, then rename)."""
    with atomic_open(path, "wb") as handle:
        np.savez_compressed(handle, **episode)
