"""``zsrl replay``: an ExORL-format dataset re-simulated under the installed MuJoCo.

ExORL's buffers were written by an older MuJoCo, so their observations and physics drift from
what today's simulator does with the same actions. As td_jepa_public's
``scripts/data_processing/exorl/update_data.py`` and Meta Motivo's ExORL example do, each episode
is restarted from its first stored physics state (derived quantities recomputed) and stepped
with its stored actions 1..T; the replayed observations, physics and the domain's first task's
rewards replace the stored ones (rewards are relabelled from physics anyway). Optionally every
row gets a ``pixels`` frame [64, 64, 3] uint8 (the domain's pixel camera; td_jepa_public stores
them channel-first, [3, 64, 64]).

The new dataset is written under ``<data_root>/<source>_replayed/<domain>/<dataset>/``, so the
original stays untouched and ``source=<source>_replayed`` trains on it. Each episode file is
written atomically under its stored name, so a rerun skips what is there (resumable); ``workers``
processes share the episodes. ``replay_report.csv`` gives each episode's drift: the largest
absolute difference of the stored and the replayed observations and physics, and the first row
whose observation differs by more than ``DRIFT_ATOL``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from zsrl_bench.core.atomic import atomic_open, write_json
from zsrl_bench.core.domains import DMC_DOMAINS
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.offscreen_gl import check_offscreen_gl, install_hint
from zsrl_bench.core.paths import dataset_dir
from zsrl_bench.data.exorl import (
    KEYS,
    DatasetError,
    buffer_dir,
    episode_files,
    read_episode,
    write_episode,
)
from zsrl_bench.data.workers import worker_pool

PIXELS = 64  # frame size, as td_jepa_public's replay
DRIFT_ATOL = 1e-4  # an observation entry further off than this marks the row where drift starts
REPLAYABLE_SOURCES = ("exorl", "local")
REPORT_COLUMNS = ("episode", "rows", "max_obs_drift", "max_physics_drift", "first_drift_row")


def replayed_source(source: str) -> str:
    """The source name a replay of ``source`` is written under (``exorl_replayed``)."""
    return f"{source}_replayed"


@dataclass(frozen=True)
class Drift:
    """How far one stored episode is from its replay (see the module doc)."""

    episode: str
    rows: int
    max_obs_drift: float
    max_physics_drift: float
    first_drift_row: int | None  # None: no observation entry off by more than DRIFT_ATOL


class _Replayer:
    """One worker's environment of the domain: replays episodes one after another."""

    def __init__(self, domain: str, pixels: bool):
        from zsrl_bench.envs import get_domain
        from zsrl_bench.envs.batch import EnvBatch  # MuJoCo: only in the replaying processes

        self.spec = get_domain(domain).spec
        self.batch = EnvBatch(domain, [self.spec.tasks[0]], workers=1)
        self.pixels = pixels

    def _frame(self) -> np.ndarray:
        physics = self.batch.envs[0].physics
        return np.asarray(physics.render(PIXELS, PIXELS, camera_id=self.spec.pixel_camera),
                          dtype=np.uint8)

    def replay(self, episode: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The episode re-simulated: the five ExORL keys (+ ``pixels`` [T+1, 64, 64, 3])."""
        states, actions = episode["physics"], episode["action"]
        self.batch.reset([0])
        observations = [self.batch.start_from(0, states[0])]
        physics = [self.batch.envs[0].physics_state()]
        rewards, frames = [0.0], [self._frame()] if self.pixels else []
        index = np.array([0])
        for action in actions[1:]:
            obs, reward, _ = self.batch.step(np.asarray(action, np.float32)[None], index)
            observations.append(obs[0])
            physics.append(self.batch.envs[0].physics_state())
            rewards.append(float(reward[0]))
            if self.pixels:
                frames.append(self._frame())
        rows = len(observations)
        out = {"observation": np.stack(observations).astype(np.float32),
               "action": np.asarray(actions, np.float32),
               "reward": np.asarray(rewards, np.float32).reshape(rows, 1),
               "discount": np.asarray(episode["discount"], np.float32).reshape(rows, 1),
               "physics": np.stack(physics).astype(np.float64)}
        if self.pixels:
            out["pixels"] = np.stack(frames)
        return out


_WORKER: _Replayer | None = None


def _init_worker(domain: str, pixels: bool) -> None:
    global _WORKER
    _WORKER = _Replayer(domain, pixels)


def drift_of(name: str, stored: dict[str, np.ndarray], replayed: dict[str, np.ndarray]) -> Drift:
    """The drift between a stored episode and its replay."""
    obs = np.abs(stored["observation"].astype(np.float64) - replayed["observation"])
    phys = np.abs(stored["physics"] - replayed["physics"])
    off = np.flatnonzero(obs.max(axis=1) > DRIFT_ATOL)
    return Drift(name, len(obs), float(obs.max()), float(phys.max()),
                 int(off[0]) if len(off) else None)


def _replay_file(path: Path, out_buffer: Path) -> Drift:
    assert _WORKER is not None, "the worker was not initialised"
    stored = read_episode(path)
    spec = _WORKER.spec
    for key, width in (("observation", spec.obs_dim), ("physics", spec.physics_dim),
                       ("action", spec.action_dim)):
        shape = stored[key].shape
        if len(shape) != 2 or shape[1] != width:
            raise DatasetError(f"{path}: {key} of shape {shape}, domain {spec.name} has "
                               f"{width}; is this the right domain's data?")
    replayed = _WORKER.replay(stored)
    write_episode(out_buffer / path.name, replayed)
    return drift_of(path.name, stored, replayed)


def _existing_drift(path: Path, out_file: Path) -> Drift:
    """The drift of an episode replayed by an earlier run (its file is complete: atomic)."""
    return drift_of(path.name, read_episode(path), read_episode(out_file))


def replay_dataset(root: Path, source: str, domain: str, dataset: str, pixels: bool = False,
                   workers: int = 1, progress: Callable[[int, int], None] | None = None
                   ) -> tuple[Path, list[Drift]]:
    """Replay every episode of ``<root>/<source>/<domain>/<dataset>`` into the replayed source's
    folder (module doc); returns that folder and each episode's drift, in file order."""
    if source not in REPLAYABLE_SOURCES:
        raise UserError(f"source={source}: replay reads the ExORL layout of "
                        f"{' or '.join(REPLAYABLE_SOURCES)}")
    if domain not in DMC_DOMAINS:
        raise UserError(f"domain={domain}: replay re-simulates the DeepMind Control domains "
                        f"({', '.join(DMC_DOMAINS)})")
    src = dataset_dir(root, source, domain, dataset)
    files = episode_files(src)  # a missing or empty dataset is one line naming the folder
    out = dataset_dir(root, replayed_source(source), domain, dataset)
    out_buffer = buffer_dir(out)
    out_buffer.mkdir(parents=True, exist_ok=True)
    meta_path = out / "meta.json"
    import mujoco

    if meta_path.is_file():  # a resumed replay must add episodes of the same kind
        earlier = json.loads(meta_path.read_text())
        if bool(earlier.get("pixels")) != pixels:
            raise UserError(f"{out} was replayed with pixels={str(earlier.get('pixels')).lower()}; "
                            f"rerun with that, or delete the folder to replay anew")
        if earlier.get("mujoco") != mujoco.__version__:
            raise UserError(f"{out} was replayed under MuJoCo {earlier.get('mujoco')}, this is "
                            f"{mujoco.__version__}; delete the folder to replay every episode "
                            f"under one simulator")
    if pixels:
        check_offscreen_gl("pixels=true", install_hint("nothing was replayed"))

    write_json(meta_path, {"replayed_from": str(src), "domain": domain, "dataset": dataset,
                           "pixels": pixels, "pixel_size": PIXELS if pixels else None,
                           "mujoco": mujoco.__version__, "keys": [*KEYS, *(
                               ["pixels"] if pixels else [])],
                           "rule": "first stored physics state, then the stored actions 1..T"})
    todo = [p for p in files if not (out_buffer / p.name).is_file()]
    drifts: dict[str, Drift] = {p.name: _existing_drift(p, out_buffer / p.name)
                                for p in files if p not in todo}
    done = len(drifts)
    if progress is not None:
        progress(done, len(files))
    if workers <= 1 or len(todo) <= 1:
        _init_worker(domain, pixels)
        for path in todo:
            drifts[path.name] = _replay_file(path, out_buffer)
            done += 1
            if progress is not None:
                progress(done, len(files))
    else:
        with worker_pool(workers, _init_worker, (domain, pixels)) as pool:
            futures = {pool.submit(_replay_file, p, out_buffer): p for p in todo}
            for future in futures:
                drifts[futures[future].name] = future.result()
                done += 1
                if progress is not None:
                    progress(done, len(files))
    ordered = [drifts[p.name] for p in files]
    with atomic_open(out / "replay_report.csv", "w") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(REPORT_COLUMNS), lineterminator="\n")
        writer.writeheader()
        writer.writerows(asdict(d) for d in ordered)
    return out, ordered
