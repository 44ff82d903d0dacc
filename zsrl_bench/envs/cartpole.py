"""Cartpole: dm_control's cart-pole with its four tasks (balance, balance_sparse, swingup,
swingup_sparse), as ExORL loads them (``suite.load``, flat observations).

balance starts upright, swingup hanging down (the suite's ``Balance(swing_up=...)`` initial
states); the sparse tasks reward cart and pole inside bounds, the smooth ones an upright, centred,
slow pole with a small control. Observations are the cart position, the pole's (cos, sin) [2]
and qvel [2]; an episode is 10 s at 0.01 s, 1000 steps.

The smooth reward reads ``physics.control()``: a relabelled state keeps the fresh physics's zero
control (ExORL's ``relable_episode`` restores the state only), so it scores small_control = 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.suite import cartpole as suite_cartpole
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["cartpole"]

CART_RANGE = (-0.25, 0.25)  # the sparse tasks' bounds (the suite's Balance constants)
ANGLE_COSINE_RANGE = (0.995, 1.0)
_TIME_LIMIT = 10.0
SWING_UP = {"balance": False, "balance_sparse": False, "swingup": True, "swingup_sparse": True}


POLE = "pole_1"  # the pole's body


def reward_inputs(physics: Any) -> np.ndarray:
    """[4] what the rewards read: cart position, pole cos (xmat zz), pole angular velocity and
    the control."""
    data = physics.data
    pole = physics.model.name2id(POLE, "body")
    return np.array([data.qpos[0], data.xmat[pole, 8], data.qvel[1], data.ctrl[0]])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [4], or a stack of them [n, 4] (vectorised)."""
    cart, cosine, angular_velocity, ctrl = np.moveaxis(np.asarray(inputs), -1, 0)
    sparse = tolerance(cart, CART_RANGE) * tolerance(cosine, ANGLE_COSINE_RANGE)
    upright = (cosine + 1) / 2
    centered = (1 + tolerance(cart, margin=2)) / 2
    small_control = (4 + tolerance(ctrl, margin=1, value_at_margin=0, sigmoid="quadratic")) / 5
    small_velocity = (1 + tolerance(angular_velocity, margin=5)) / 2
    smooth = upright * small_control * small_velocity * centered
    return {"balance": smooth, "balance_sparse": sparse, "swingup": smooth,
            "swingup_sparse": sparse}


def task_rewards(physics: Any) -> dict[str, float]:
    """Every cartpole task's reward from a physics whose derived quantities are up to date."""
    return {task: float(v) for task, v in rewards_from_inputs(reward_inputs(physics)).items()}


class _CartpoleTask(RewardTask, suite_cartpole.Balance):
    """The suite's ``Balance`` task (its initial state for the task) with our reward function."""

    reward_fn = staticmethod(task_rewards)

    def __init__(self, task: str, random: Any = None):
        super().__init__(swing_up=SWING_UP[task], sparse=task.endswith("_sparse"), random=random)
        self.task_name = task


def make_physics() -> suite_cartpole.Physics:
    return suite_cartpole.Physics.from_xml_string(*suite_cartpole.get_model_and_assets())


def make_env(task: str, seed: int) -> DomainEnv:
    env = control.Environment(make_physics(), _CartpoleTask(task, random=seed),
                              time_limit=_TIME_LIMIT)
    return DomainEnv(env, SPEC)
