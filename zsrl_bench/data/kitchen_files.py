"""Franka Kitchen datasets from local HDF5 files, read with h5py into the project's RawDataset.

Two layouts (no network, no Minari/D4RL runtime needed):

- **Minari v2** ``D4RL/kitchen/{mixed,partial,complete}-v2``: ``<root>/D4RL/kitchen/<name>-v2/
  data/main_data.hdf5``; one group ``episode_<i>`` per episode with ``observations/observation``
  [T+1, 59] (plus achieved/desired goal groups, ignored), ``actions`` [T, 9], ``rewards``,
  ``terminations``, ``truncations``. ``<root>`` is the first of ``<data_root>/minari``,
  ``$MINARI_DATASETS_PATH``, ``~/.minari/datasets`` holding the file.
- **D4RL v0** ``kitchen-{mixed,partial,complete}-v0.hdf5`` (or D4RL's download names): flat
  ``observations`` [N, 60], ``actions`` [N, 9], ``rewards``, ``terminals``, ``timeouts``; looked
  up in ``<data_root>/d4rl``, ``$D4RL_DATASET_DIR``, ``~/.d4rl/datasets``.

Rows follow the ExORL layout (``zsrl_bench.data.dataset``): an episode of T transitions is T+1
rows, row 0 holding a zero dummy action. Minari episodes map one to one. A D4RL v0 episode is a
run of L samples ending at a ``terminals`` or ``timeouts`` flag (or the file's end); sample i is
(obs_i, action_i) and obs_{i+1} is its next state, so the episode gives L rows obs_s..obs_e and
T = L - 1 transitions: the last sample's action is dropped, because its next state is not stored
(the next row belongs to the next episode). Observations keep 30 dims (robot qpos + object qpos);
actions are clipped to [-1, 1]; episodes of fewer than 3 rows (no usable transition) are skipped.

``physics`` rows are [qpos 30, qvel 29]: from the Minari observation (noisy, as observed); for
D4RL v0 ``infos/qpos``/``infos/qvel`` when the file has them, else qpos from the observation and
qvel 0 (D4RL v0 stores no velocities; Kitchen rewards depend on positions only).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from zsrl_bench.data.dataset import RawDataset
from zsrl_bench.data.exorl import DatasetError
from zsrl_bench.envs import DomainSpec, kitchen

DATASETS = ("mixed", "partial", "complete")
MINARI_FILE = Path("data") / "main_data.hdf5"
# D4RL's own download names, besides the kitchen-<name>-v0.hdf5 spelling
D4RL_DOWNLOAD_NAMES = {
    "mixed": "kitchen_microwave_kettle_bottomburner_light-v0.hdf5",
    "partial": "kitchen_microwave_kettle_light_slider-v0.hdf5",
    "complete": "mini_kitchen_microwave_kettle_light_slider-v0.hdf5",
}


def minari_id(dataset: str) -> str:
    return f"D4RL/kitchen/{_check_name(dataset)}-v2"


def _check_name(dataset: str) -> str:
    if dataset not in DATASETS:
        raise DatasetError(f"unknown kitchen dataset {dataset!r}; known: {', '.join(DATASETS)}")
    return dataset


def _first_existing(candidates: list[Path]) -> Path:
    return next((p for p in candidates if p.is_file()), candidates[0])


def minari_candidates(dataset: str, data_root: Path) -> list[Path]:
    """Where a Minari kitchen dataset's ``main_data.hdf5`` is looked for, in order."""
    roots = [data_root / "minari"]
    if os.environ.get("MINARI_DATASETS_PATH"):
        roots.append(Path(os.environ["MINARI_DATASETS_PATH"]).expanduser())
    roots.append(Path.home() / ".minari" / "datasets")
    return [root / minari_id(dataset) / MINARI_FILE for root in roots]


def d4rl_candidates(dataset: str, data_root: Path) -> list[Path]:
    """Where a D4RL v0 kitchen file is looked for, in order."""
    names = [f"kitchen-{_check_name(dataset)}-v0.hdf5", D4RL_DOWNLOAD_NAMES[dataset]]
    roots = [data_root / "d4rl"]
    if os.environ.get("D4RL_DATASET_DIR"):
        roots.append(Path(os.environ["D4RL_DATASET_DIR"]).expanduser())
    roots.append(Path.home() / ".d4rl" / "datasets")
    return [root / name for root in roots for name in names]


def minari_path(dataset: str, data_root: Path) -> Path:
    """The Minari file to read (the first candidate when none exists)."""
    return _first_existing(minari_candidates(dataset, data_root))


def d4rl_path(dataset: str, data_root: Path) -> Path:
    """The D4RL v0 file to read (the first candidate when none exists)."""
    return _first_existing(d4rl_candidates(dataset, data_root))


def _h5py():
    try:
        import h5py  # noqa: PLC0415
    except ImportError as err:
        raise DatasetError("reading Kitchen HDF5 files needs h5py: "
                           "`pip install \"minari[hdf5]==0.5.4\"` (or h5py)") from err
    return h5py


def _missing_minari(path: Path, dataset: str, data_root: Path) -> DatasetError:
    target = data_root / "minari" / minari_id(dataset)
    return DatasetError(
        f"no Minari dataset {minari_id(dataset)} at {path} (also looked under "
        f"$MINARI_DATASETS_PATH and ~/.minari/datasets); on a machine with internet run "
        f"`minari download {minari_id(dataset)}` and copy ~/.minari/datasets/{minari_id(dataset)} "
        f"to {target}")


def _missing_d4rl(path: Path, dataset: str) -> DatasetError:
    return DatasetError(
        f"no D4RL file for kitchen-{dataset}-v0 at {path} (also looked for "
        f"{D4RL_DOWNLOAD_NAMES[dataset]} and under $D4RL_DATASET_DIR, ~/.d4rl/datasets); download "
        f"it on a machine with internet (D4RL's kitchen-{dataset}-v0 URL, or `gym.make("
        f"'kitchen-{dataset}-v0').get_dataset()` with d4rl) and copy it to that path")


def _episode_number(name: str) -> int:
    try:
        return int(name.split("_", 1)[1])
    except (IndexError, ValueError):
        return -1


def _minari_episodes(path: Path, max_episodes: int | None
                     ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(observations [T+1, 59], actions [T, 9]) per episode, in episode-id order."""
    with _h5py().File(path, "r") as handle:
        names = sorted((k for k in handle if k.startswith("episode_")), key=_episode_number)
        if not names:
            raise DatasetError(f"{path}: no episode_<i> groups; is this a Minari dataset file?")
        for name in names[:max_episodes]:
            group = handle[name]
            observations = group["observations"]
            if not hasattr(observations, "shape"):  # a Dict observation space: a group
                observations = observations["observation"]
            obs, actions = np.asarray(observations), np.asarray(group["actions"])
            if obs.ndim != 2 or obs.shape[1] != kitchen.MINARI_OBS_DIM:
                raise DatasetError(f"{path}/{name}: observation shape {obs.shape}; a Minari "
                                   f"kitchen observation is [T+1, {kitchen.MINARI_OBS_DIM}]")
            if len(obs) != len(actions) + 1:
                raise DatasetError(f"{path}/{name}: {len(obs)} observations for {len(actions)} "
                                   "actions; expected T+1 observations for T actions")
            yield obs, actions


def _d4rl_episodes(path: Path, max_episodes: int | None
                   ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(observations [L, 60], actions [L-1, 9], physics [L, 59]) per episode, in file order."""
    with _h5py().File(path, "r") as handle:
        for key in ("observations", "actions"):
            if key not in handle:
                raise DatasetError(f"{path}: no {key!r} array; is this a D4RL v0 kitchen file?")
        obs, actions = np.asarray(handle["observations"]), np.asarray(handle["actions"])
        count = len(obs)
        if obs.ndim != 2 or obs.shape[1] != kitchen.D4RL_OBS_DIM or len(actions) != count:
            raise DatasetError(f"{path}: observations {obs.shape}, actions {actions.shape}; a D4RL "
                               f"v0 kitchen file has [N, {kitchen.D4RL_OBS_DIM}] and [N, 9]")
        ends = np.zeros(count, dtype=bool)
        for key in ("terminals", "timeouts"):
            if key in handle:
                ends |= np.asarray(handle[key]).reshape(-1).astype(bool)
        ends[-1] = True
        if "infos/qpos" in handle and "infos/qvel" in handle:
            physics = np.concatenate([np.asarray(handle["infos/qpos"], np.float64),
                                      np.asarray(handle["infos/qvel"], np.float64)], axis=1)
        else:
            physics = np.concatenate([obs[:, :kitchen.NQ].astype(np.float64),
                                      np.zeros((count, kitchen.NV))], axis=1)
    stops = np.flatnonzero(ends) + 1
    starts = np.concatenate([[0], stops[:-1]])
    for start, stop in list(zip(starts, stops, strict=True))[:max_episodes]:
        yield obs[start:stop], actions[start:stop - 1], physics[start:stop]


def _assemble(episodes: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]], path: Path,
              spec: DomainSpec) -> RawDataset:
    """RawDataset from (observations [T+1, 30], actions [T, a], physics [T+1, p]) episodes."""
    observations, actions, physics, lengths = [], [], [], []
    for obs, act, phys in episodes:
        if len(obs) < 3:
            continue  # no transition with a next action: nothing usable
        if act.shape[1] != spec.action_dim:
            raise DatasetError(f"{path}: action width {act.shape[1]} does not match domain "
                               f"{spec.name} ({spec.action_dim})")
        observations.append(obs.astype(np.float32))
        dummy = np.zeros((1, spec.action_dim), np.float32)
        actions.append(np.concatenate([dummy, np.clip(act, -1.0, 1.0).astype(np.float32)]))
        physics.append(phys.astype(np.float64))
        lengths.append(len(obs))
    if not lengths:
        raise DatasetError(f"{path}: no episode with at least 2 transitions")
    return RawDataset(observations=np.concatenate(observations), actions=np.concatenate(actions),
                      physics=np.concatenate(physics),
                      episode_starts=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                      files=[path] * len(lengths))


def _check_max(max_episodes: int | None) -> None:
    if max_episodes is not None and max_episodes < 1:
        raise DatasetError(f"max_episodes={max_episodes}: must be at least 1")


def load_minari(dataset: str, data_root: Path, spec: DomainSpec,
                max_episodes: int | None = None) -> RawDataset:
    """The Minari v2 kitchen dataset ``dataset`` (mixed/partial/complete) as a RawDataset.

    ``files`` holds the HDF5 path once per episode (so the dataset id follows the file).
    """
    _check_max(max_episodes)
    path = minari_path(dataset, data_root)
    if not path.is_file():
        raise _missing_minari(path, dataset, data_root)
    episodes = ((kitchen.observation_from_minari(obs), act, kitchen.physics_from_minari(obs))
                for obs, act in _minari_episodes(path, max_episodes))
    return _assemble(episodes, path, spec)


def load_d4rl(dataset: str, data_root: Path, spec: DomainSpec,
              max_episodes: int | None = None) -> RawDataset:
    """The D4RL v0 kitchen file ``kitchen-<dataset>-v0`` as a RawDataset (see the module doc)."""
    _check_max(max_episodes)
    path = d4rl_path(dataset, data_root)
    if not path.is_file():
        raise _missing_d4rl(path, dataset)
    episodes = ((kitchen.observation_from_d4rl(obs), act, phys)
                for obs, act, phys in _d4rl_episodes(path, max_episodes))
    return _assemble(episodes, path, spec)
