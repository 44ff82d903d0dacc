"""A run's identity, without torch: the ``config.yaml`` a run writes and how two of them differ.

A run record's ``config.yaml`` has two sections: ``train`` (the ``TrainConfig`` fields that
decide what is computed, with ``agent`` the canonical overrides) and ``algorithm`` (the method's
resolved config: field defaults, per-run rows, preset, overrides). Two comparisons use it:

- ``config_difference`` compares a record with the exact file a run would write now; building
  that file needs the method's config class, so the trainer (and ``zsrl grid``, which loads the
  methods anyway) use it.
- ``grid_difference`` compares a record with what a grid cell *states*: every ``train`` field,
  and each ``agent.<field>`` the cell sets against the record's resolved value. It needs no
  method code, so ``zsrl status`` and ``zsrl report`` answer without importing torch. What it
  cannot see is a method's code defaults changed since the record was written; the exact check
  catches that when the cell is launched or resumed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from zsrl_bench.core.config import to_dict
from zsrl_bench.core.errors import UserError
from zsrl_bench.records.runs import with_legacy_values
from zsrl_bench.training.config import LOCATION_FIELDS, TrainConfig

LOCATION_KEYS = frozenset(f"train.{name}" for name in LOCATION_FIELDS)  # config.yaml keys
# TrainConfig fields that change nothing computed (how it runs, where it is mirrored)
HOW_IT_RUNS = ("progress", "eval_workers", "threads", "logger", "wandb_project", "wandb_mode")


def train_section(cfg: TrainConfig, overrides: dict[str, Any]) -> dict[str, Any]:
    """The ``train`` section of ``cfg``'s config.yaml, ``agent`` set to ``overrides``."""
    train = to_dict(cfg)
    for key in HOW_IT_RUNS:
        train.pop(key)
    train["agent"] = overrides
    return train


def run_config(cfg: TrainConfig, algorithm: dict[str, Any], defaults: dict[str, Any]
               ) -> dict[str, dict[str, Any]]:
    """{"train": ..., "algorithm": ...} of a run of ``cfg`` whose resolved method config is
    ``algorithm`` and whose defaults before ``agent.*`` overrides are ``defaults`` (plain
    dicts): what config.yaml holds (:func:`config_yaml`)."""
    # an override equal to its default is no override: `agent.lr=<default>` is the same run
    overrides = {k: v for k, v in algorithm.items() if defaults.get(k) != v}
    return {"train": train_section(cfg, overrides), "algorithm": algorithm}


def config_yaml(config: dict[str, dict[str, Any]]) -> str:
    """The config.yaml text of a :func:`run_config`."""
    return OmegaConf.to_yaml(config)


def read_run_config(path: Path) -> dict[str, Any]:
    """A record's config.yaml as ``{section: {key: value}}``; an unreadable one is a one-line
    error that names the file and says what to do."""
    try:
        old = OmegaConf.to_container(OmegaConf.load(path))
        if not isinstance(old, dict) or not all(isinstance(v, dict) or v is None
                                                for v in old.values()):
            raise ValueError("not a mapping of sections")
    except Exception as err:  # noqa: BLE001 - any unreadable file: say which
        detail = (" ".join(str(err).split()) or type(err).__name__)[:120]
        raise UserError(f"{path}: not a readable run config ({detail}); restore it, or move the "
                        f"run folder away to train it again") from None
    return {str(k): dict(v or {}) for k, v in old.items()}


def _train_differences(old_train: dict[str, Any], new_train: dict[str, Any]) -> list[str]:
    """``train.<key>`` names that differ, ``agent`` and locations aside; a field added since the
    old file was written reads as it behaved then, else as its default."""
    defaults = to_dict(TrainConfig())
    old = {**{k: defaults[k] for k in new_train if k in defaults}, **with_legacy_values(old_train)}
    keys = sorted((set(old) | set(new_train)) - {"agent"})
    return [f"train.{k}" for k in keys
            if old.get(k) != new_train.get(k) and f"train.{k}" not in LOCATION_KEYS]


def config_difference(path: Path, expected_yaml: str) -> list[str]:
    """The ``section.key`` names, locations aside, in which the config file ``path`` differs
    from ``expected_yaml`` ([] when equal, absent, or equal once the fields it predates are read
    as they behaved then; ["layout"] when only the text differs otherwise)."""
    if not path.is_file() or path.read_text() == expected_yaml:
        return []
    old = read_run_config(path)
    new = {str(k): dict(v or {}) for k, v in
           OmegaConf.to_container(OmegaConf.create(expected_yaml)).items()}
    old_train, new_train = old.get("train", {}), new.get("train", {})
    diff = _train_differences(old_train, new_train)
    if old_train.get("agent") != new_train.get("agent"):
        diff.append("train.agent")
    old_alg, new_alg = old.get("algorithm", {}), new.get("algorithm", {})
    diff += [f"algorithm.{k}" for k in sorted(set(old_alg) | set(new_alg))
             if old_alg.get(k) != new_alg.get(k)]
    diff += [f"{s}.{k}" for s in sorted((set(old) | set(new)) - {"train", "algorithm"})
             for k in sorted(set(old.get(s, {})) | set(new.get(s, {})))
             if old.get(s, {}).get(k) != new.get(s, {}).get(k)]
    if diff:
        return sorted(diff)
    moved = any(old_train.get(k) != new_train.get(k) for k in LOCATION_FIELDS)
    predated = any(k not in old_train for k in new_train)
    return [] if moved or predated else ["layout"]


def _plain(value: Any) -> Any:
    """``value`` as config.yaml would read back (lists, not tuples; YAML scalars)."""
    return OmegaConf.to_container(OmegaConf.create({"v": value}))["v"]


def grid_difference(path: Path, cfg: TrainConfig) -> list[str]:
    """The ``section.key`` names in which the record ``path`` differs from what the cell ``cfg``
    states ([] when none, or no record): every ``train`` field; each ``agent.<field>`` it sets
    against the record's resolved ``algorithm.<field>``; and each override the record ran with
    that the cell no longer sets. Needs no method code (see the module docstring)."""
    if not path.is_file():
        return []
    old = read_run_config(path)
    old_train, old_alg = old.get("train", {}), old.get("algorithm", {})
    overrides = _plain(dict(cfg.agent))
    diff = _train_differences(old_train, _plain(train_section(cfg, {})))
    missing = object()  # a field the record's method config lacks differs from any value
    diff += [f"algorithm.{k}" for k, v in overrides.items() if old_alg.get(k, missing) != v]
    diff += [f"algorithm.{k}" for k in dict(old_train.get("agent") or {}) if k not in overrides]
    return sorted(set(diff))
