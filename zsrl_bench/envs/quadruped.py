"""Quadruped: dm_control's quadruped with ExORL's four tasks (stand, walk, run, jump).

walk and run are the suite's ``Move`` task; stand and jump are URLB's custom tasks, built on the
same model (floor size 10; run uses the suite's floor size 100) and the same initial state.
"""

from __future__ import annotations

from typing import Any

from dm_control.rl import control
from dm_control.suite import common
from dm_control.suite import quadruped as suite_quadruped
from dm_control.utils.rewards import tolerance

from zsrl_bench.envs.base import DomainEnv, DomainSpec, RewardTask

SPEC = DomainSpec("quadruped", ("stand", "walk", "run", "jump"), obs_dim=78, action_dim=12,
                  physics_dim=57, episode_length=1000)

WALK_SPEED = 0.5
RUN_SPEED = 5.0
JUMP_HEIGHT = 1.0
_TIME_LIMIT = 20.0
_CONTROL_TIMESTEP = 0.02


def task_rewards(physics: Any) -> dict[str, float]:
    """Every quadruped task's reward from a physics whose derived quantities are up to date."""
    data, model = physics.data, physics.model
    torso = model.name2id("torso", "body")
    upright = tolerance(data.xmat[torso, 8], (1.0, float("inf")), sigmoid="linear", margin=2.0,
                        value_at_margin=0.0)
    sensor = model.name2id("velocimeter", "sensor")
    velocity_x = data.sensordata[model.sensor_adr[sensor]]
    com_height = data.subtree_com[torso, 2]

    def moving(speed: float) -> float:
        return tolerance(velocity_x, (speed, float("inf")), margin=speed, value_at_margin=0.5,
                         sigmoid="linear")

    jumping = tolerance(com_height, (JUMP_HEIGHT, float("inf")), margin=JUMP_HEIGHT,
                        value_at_margin=0.5, sigmoid="linear")
    return {
        "stand": float(upright),
        "walk": float(upright * moving(WALK_SPEED)),
        "run": float(upright * moving(RUN_SPEED)),
        "jump": float(upright * jumping),
    }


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
