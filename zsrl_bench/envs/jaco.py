"""Jaco: dm_control's Jaco arm reaching a fixed target site (ExORL/URLB's four reach tasks).

Built on dm_control's manipulation ``Reach`` task with ``use_site=True`` and the target bounding
box collapsed to one point per task. The observation is the 42 "perfect features" (arm joint
pos/torque/vel, hand joint pos/vel, pinch site pos/rmat) without the target position.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control import composer, mjcf
from dm_control.manipulation import reach
from dm_control.manipulation.shared import arenas, constants, observations, robots, workspaces
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["jaco"]

TARGETS: dict[str, tuple[float, float, float]] = {
    "reach_top_left": (-0.09, 0.09, 0.001),
    "reach_top_right": (0.09, 0.09, 0.001),
    "reach_bottom_left": (-0.09, -0.09, 0.001),
    "reach_bottom_right": (0.09, -0.09, 0.001),
}
TARGET_RADIUS = 0.05
TCP_SITE = "jaco_arm/jaco_hand/pinchsite"
_TIME_LIMIT = 10.0
OBS_KEYS = (
    "jaco_arm/joints_pos", "jaco_arm/joints_torque", "jaco_arm/joints_vel",
    "jaco_arm/jaco_hand/joints_pos", "jaco_arm/jaco_hand/joints_vel",
    "jaco_arm/jaco_hand/pinch_site_pos", "jaco_arm/jaco_hand/pinch_site_rmat",
)


def reward_inputs(physics: Any) -> np.ndarray:
    """[3] the TCP (pinch site) position, from a physics whose kinematics are up to date."""
    return np.array(physics.data.site_xpos[physics.model.name2id(TCP_SITE, "site")])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [3], or a stack of them [n, 3] (vectorised)."""
    tcp = np.asarray(inputs)
    return {task: tolerance(np.linalg.norm(tcp - np.asarray(target), axis=-1),
                            (0.0, TARGET_RADIUS), margin=TARGET_RADIUS)
            for task, target in TARGETS.items()}


def task_rewards(physics: Any) -> dict[str, float]:
    """Every jaco task's reward from a physics whose kinematics are up to date."""
    rewards = rewards_from_inputs(reward_inputs(physics))
    return {task: float(value) for task, value in rewards.items()}


class _FixedReach(RewardTask, reach.Reach):
    reward_fn = staticmethod(task_rewards)

    def initialize_episode(self, physics: Any, random_state: np.random.RandomState) -> None:
        """dm_control's ``Reach`` draws the target last from its (here one-point) box; the
        ExORL task the data come from (``custom_dmc_tasks/jaco.py`` ``MultiTaskReach`` in
        zero-shot-rl and BREEZE) sets the fixed target without a draw. Same episode start for
        a seed, but a second reset of one environment starts where the references' does."""
        self._hand.set_grasp(physics, close_factors=random_state.uniform())
        self._tcp_initializer(physics, random_state)
        physics.bind(self._target).pos = TARGETS[self.task_name]


def _make_task(task: str) -> _FixedReach:
    obs_settings = observations.PERFECT_FEATURES
    target = TARGETS[task]
    site_workspace = reach._SITE_WORKSPACE
    workspace = site_workspace._replace(
        target_bbox=workspaces.BoundingBox(lower=target, upper=target))
    reach_task = _FixedReach(
        arena=arenas.Standard(), arm=robots.make_arm(obs_settings=obs_settings),
        hand=robots.make_hand(obs_settings=obs_settings), prop=None, obs_settings=obs_settings,
        workspace=workspace, control_timestep=constants.CONTROL_TIMESTEP)
    reach_task.task_name = task
    # The target is fixed per task, so it is not part of the observation (42 dims).
    reach_task.task_observables["target_position"].enabled = False
    return reach_task


def make_env(task: str, seed: int) -> DomainEnv:
    env = composer.Environment(_make_task(task), time_limit=_TIME_LIMIT, random_state=seed,
                               strip_singleton_obs_buffer_dim=True)
    return DomainEnv(env, SPEC, obs_keys=OBS_KEYS)


def make_physics() -> Any:
    """A physics for relabeling: the target site is not used by ``task_rewards``.

    Compiled from the task's MJCF model as ``composer.Environment`` does. (An environment's
    ``physics`` is only a weak proxy: it dies with the environment, so it is not returned.)
    """
    return mjcf.Physics.from_mjcf_model(_make_task(SPEC.tasks[0]).root_entity.mjcf_model)
