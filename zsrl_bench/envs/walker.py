"""Walker: dm_control's planar walker with ExORL's four tasks (stand, walk, run, flip) and the
field's ``spin`` (td_jepa_public ``metamotivo/envs/dmc_tasks/walker.py``: the torso's angular
momentum about y at least 10, linear from 0, and nothing else: no standing term; its module's
``_SPIN_SPEED = 5`` is flip's bound, the spin branch states 10). Same model and initial state as
the suite's (td_jepa_public's walker.xml differs only in its include paths)."""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.suite import walker as suite_walker
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["walker"]

STAND_HEIGHT = 1.2
WALK_SPEED = 1.0
RUN_SPEED = 8.0
SPIN_SPEED = 5.0
SPIN_TASK_SPEED = 10.0  # the field's `spin` (see the module doc)
_TIME_LIMIT = 25.0
_CONTROL_TIMESTEP = 0.025


def reward_inputs(physics: Any) -> np.ndarray:
    """[4] the quantities the rewards depend on: torso height, torso zz, subtree x velocity,
    subtree angular momentum y (from a physics whose derived quantities are up to date)."""
    data, model = physics.data, physics.model
    torso = model.name2id("torso", "body")
    velocity_x = data.sensordata[model.sensor_adr[model.name2id("torso_subtreelinvel", "sensor")]]
    return np.array([data.xpos[torso, 2], data.xmat[torso, 8], velocity_x,
                     data.subtree_angmom[torso, 1]])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [4], or a stack of them [n, 4] (vectorised)."""
    height, torso_zz, velocity_x, angular_momentum_y = np.moveaxis(np.asarray(inputs), -1, 0)
    standing = tolerance(height, (STAND_HEIGHT, float("inf")), margin=STAND_HEIGHT / 2)
    upright = (1.0 + torso_zz) / 2.0
    stand = (3.0 * standing + upright) / 4.0

    def moving(speed: float) -> Any:
        return tolerance(velocity_x, (speed, float("inf")), margin=speed / 2,
                         value_at_margin=0.5, sigmoid="linear")

    spin = tolerance(angular_momentum_y, (SPIN_SPEED, float("inf")), margin=SPIN_SPEED,
                     value_at_margin=0.0, sigmoid="linear")
    return {
        "stand": stand,
        "walk": stand * (5.0 * moving(WALK_SPEED) + 1.0) / 6.0,
        "run": stand * (5.0 * moving(RUN_SPEED) + 1.0) / 6.0,
        "flip": stand * (5.0 * spin + 1.0) / 6.0,
        "spin": tolerance(angular_momentum_y, (SPIN_TASK_SPEED, float("inf")),
                          margin=SPIN_TASK_SPEED, value_at_margin=0.0, sigmoid="linear"),
    }


def task_rewards(physics: Any) -> dict[str, float]:
    """Every walker task's reward from a physics whose derived quantities are up to date."""
    rewards = rewards_from_inputs(reward_inputs(physics))
    return {task: float(value) for task, value in rewards.items()}


class _WalkerTask(RewardTask, suite_walker.PlanarWalker):
    """The suite's walker task (initial state, observations) with our reward function."""

    reward_fn = staticmethod(task_rewards)

    def __init__(self, task: str, random: Any = None):
        # The suite's move speed only matters to its own reward, which we replace.
        super().__init__(move_speed=0.0, random=random)
        self.task_name = task


def make_physics() -> suite_walker.Physics:
    return suite_walker.Physics.from_xml_string(*suite_walker.get_model_and_assets())


def make_env(task: str, seed: int) -> DomainEnv:
    env = control.Environment(make_physics(), _WalkerTask(task, random=seed),
                              time_limit=_TIME_LIMIT, control_timestep=_CONTROL_TIMESTEP)
    return DomainEnv(env, SPEC)
