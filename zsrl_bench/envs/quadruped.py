"""Quadruped: dm_control's quadruped with ExORL's four tasks (stand, walk, run, jump).

walk and run are the suite's ``Move`` task; stand and jump are URLB's custom tasks, built on the
same model (floor size 10; run uses the suite's floor size 100) and the same initial state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.suite import common
from dm_control.suite import quadruped as suite_quadruped
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["quadruped"]

WALK_SPEED = 0.5
RUN_SPEED = 5.0
JUMP_HEIGHT = 1.0
_TIME_LIMIT = 20.0
_CONTROL_TIMESTEP = 0.02


def reward_inputs(physics: Any) -> np.ndarray:
    """[3] the quantities the rewards depend on: torso zz, velocimeter x, centre-of-mass height
    (from a physics whose derived quantities are up to date)."""
    data, model = physics.data, physics.model
    torso = model.name2id("torso", "body")
    velocity_x = data.sensordata[model.sensor_adr[model.name2id("velocimeter", "sensor")]]
    return np.array([data.xmat[torso, 8], velocity_x, data.subtree_com[torso, 2]])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [3], or a stack of them [n, 3] (vectorised)."""
    torso_zz, velocity_x, com_height = np.moveaxis(np.asarray(inputs), -1, 0)
    upright = tolerance(torso_zz, (1.0, float("inf")), sigmoid="linear", margin=2.0,
                        value_at_margin=0.0)

    def moving(speed: float) -> Any:
        return tolerance(velocity_x, (speed, float("inf")), margin=speed, value_at_margin=0.5,
                         sigmoid="linear")

    jumping = tolerance(com_height, (JUMP_HEIGHT, float("inf")), margin=JUMP_HEIGHT,
                        value_at_margin=0.5, sigmoid="linear")
    return {
        "stand": upright,
        "walk": upright * moving(WALK_SPEED),
        "run": upright * moving(RUN_SPEED),
        "jump": upright * jumping,
    }


def task_rewards(physics: Any) -> dict[str, float]:
    """Every quadruped task's reward from a physics whose derived quantities are up to date."""
    rewards = rewards_from_inputs(reward_inputs(physics))
    return {task: float(value) for task, value in rewards.items()}


class _QuadrupedTask(RewardTask, suite_quadruped.Move):
    """The suite's ``Move`` task (random orientation, lifted until contact-free) with our reward."""

    reward_fn = staticmethod(task_rewards)

    def __init__(self, task: str, random: Any = None):
        super().__init__(desired_speed=0.0, random=random)
        self.task_name = task


def make_physics(task: str = "walk") -> suite_quadruped.Physics:
    floor_size = _TIME_LIMIT * (RUN_SPEED if task == "run" else WALK_SPEED)
    xml = suite_quadruped.make_model(floor_size=floor_size)
    return suite_quadruped.Physics.from_xml_string(xml, common.ASSETS)


def make_env(task: str, seed: int) -> DomainEnv:
    env = control.Environment(make_physics(task), _QuadrupedTask(task, random=seed),
                              time_limit=_TIME_LIMIT, control_timestep=_CONTROL_TIMESTEP)
    return DomainEnv(env, SPEC)
