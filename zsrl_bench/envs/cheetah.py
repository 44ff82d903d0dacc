"""Cheetah: dm_control's half-cheetah with ExORL's four tasks (run, run_backward, flip,
flip_backward) and the field's walk and walk_backward (seohongpark/HILP and td_jepa_public
``custom_dmc_tasks/cheetah.py``, ``_WALK_SPEED = 2``: run's reward at speed 2).

run is the suite's task; the other three are ExORL's ``custom_dmc_tasks/cheetah.py``, on the
suite's model (ExORL's copy differs only in the drawn size of the ground plane, which no physics
reads) and the suite's initial state (limited joints uniform in their range, 200 settling
steps). Observations are qpos without the horizontal position [8] and qvel [9]; an episode is
10 s at 0.01 s, 1000 steps. No reward reads the control.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.suite import cheetah as suite_cheetah
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["cheetah"]

RUN_SPEED = 10.0
WALK_SPEED = 2.0
SPIN_SPEED = 5.0
_TIME_LIMIT = 10.0


def reward_inputs(physics: Any) -> np.ndarray:
    """[2] what the rewards read: torso subtree x velocity, torso angular momentum about y."""
    data, model = physics.data, physics.model
    torso = model.name2id("torso", "body")
    speed = data.sensordata[model.sensor_adr[model.name2id("torso_subtreelinvel", "sensor")]]
    return np.array([speed, data.subtree_angmom[torso, 1]])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [2], or a stack of them [n, 2] (vectorised)."""
    speed, angular_momentum = np.moveaxis(np.asarray(inputs), -1, 0)

    def at_least(value: Any, target: float) -> Any:
        return tolerance(value, bounds=(target, float("inf")), margin=target, value_at_margin=0,
                         sigmoid="linear")

    return {"run": at_least(speed, RUN_SPEED), "run_backward": at_least(-speed, RUN_SPEED),
            "walk": at_least(speed, WALK_SPEED), "walk_backward": at_least(-speed, WALK_SPEED),
            "flip": at_least(angular_momentum, SPIN_SPEED),
            "flip_backward": at_least(-angular_momentum, SPIN_SPEED)}


def task_rewards(physics: Any) -> dict[str, float]:
    """Every cheetah task's reward from a physics whose derived quantities are up to date."""
    return {task: float(v) for task, v in rewards_from_inputs(reward_inputs(physics)).items()}


class _CheetahTask(RewardTask, suite_cheetah.Cheetah):
    """The suite's cheetah task (initial state, observations) with our reward function."""

    reward_fn = staticmethod(task_rewards)

    def __init__(self, task: str, random: Any = None):
        super().__init__(random=random)
        self.task_name = task


def make_physics() -> suite_cheetah.Physics:
    return suite_cheetah.Physics.from_xml_string(*suite_cheetah.get_model_and_assets())


def make_env(task: str, seed: int) -> DomainEnv:
    env = control.Environment(make_physics(), _CheetahTask(task, random=seed),
                              time_limit=_TIME_LIMIT)
    return DomainEnv(env, SPEC)
