"""Franka Kitchen: gymnasium-robotics' ``FrankaKitchen-v1``, the paper's long-horizon domain.

A 9-DoF Franka arm in a kitchen; a *task* is a set of four subtasks (an object configuration to
reach), evaluated as one goal:

- ``mixed``: microwave, kettle, bottom burner, light switch (D4RL ``kitchen-mixed``);
- ``partial``: microwave, kettle, light switch, slide cabinet (``kitchen-partial``/``complete``).

Observation (30 dims, float32): robot joint positions (9) + object positions (21), the first 30
dims of D4RL v0's observation, as HILP and BREEZE use it. From Minari v2's 59-d observation
[robot qpos 9, robot qvel 9, object qpos 21, object qvel 20] these are dims 0-8 and 18-38.
The env adds its default observation noise (robot 0.01, objects 0.0005, as Minari's data).

Actions: 9 joint velocities in [-1, 1] (the env's own range: no scaling). Episodes: 280 steps,
ending early when all four subtasks are done. Reward: the number of subtasks completed at that
step, each counted once per episode, so the return is the number completed (0-4); normalized
score = 25 x return. ``physics_state`` = [qpos 30, qvel 29] float64.

Goals (:func:`goal_observation`): the robot part of a reference dataset state, and object
positions all 0 except the task's elements at their goal values (D4RL v0's goal vector; the
non-target objects' initial positions are within 0.007 of 0). Details: ``docs/kitchen.md``.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.core.errors import UserError
from zsrl_bench.envs.base import DomainEnv

TASK_SETS: dict[str, tuple[str, ...]] = {
    "mixed": ("microwave", "kettle", "bottom burner", "light switch"),
    "partial": ("microwave", "kettle", "light switch", "slide cabinet"),
}
SPEC = DOMAIN_TABLE["kitchen"]
assert SPEC.tasks == tuple(TASK_SETS), "core/domains.py lists Kitchen's task sets"

ROBOT_DIM = 9  # robot joint positions: observation dims 0-8
NQ, NV = 30, 29  # qpos (robot 9 + objects 21, the kettle a free joint) and qvel widths
# Subtask elements as indices into qpos (= our 30-d observation) and their goal values; the same
# numbers as gymnasium-robotics' OBS_ELEMENT_INDICES / OBS_ELEMENT_GOALS (checked by a test).
ELEMENT_INDICES: dict[str, tuple[int, ...]] = {
    "bottom burner": (11, 12),
    "top burner": (15, 16),
    "light switch": (17, 18),
    "slide cabinet": (19,),
    "hinge cabinet": (20, 21),
    "microwave": (22,),
    "kettle": (23, 24, 25, 26, 27, 28, 29),
}
ELEMENT_GOALS: dict[str, tuple[float, ...]] = {
    "bottom burner": (-0.88, -0.01),
    "top burner": (-0.92, -0.01),
    "light switch": (-0.69, -0.05),
    "slide cabinet": (0.37,),
    "hinge cabinet": (0.0, 1.45),
    "microwave": (-0.75,),
    "kettle": (-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06),
}
SUCCESS_THRESHOLD = 0.3  # a subtask is done when its elements are this close (L2) to the goal
# Minari v2's 59-d observation -> our 30 dims, and -> [qpos 30, qvel 29]
MINARI_OBS_DIM = 59
MINARI_OBSERVATION = np.r_[0:9, 18:39]
MINARI_QVEL = np.r_[9:18, 39:59]
D4RL_OBS_DIM = 60  # D4RL v0: [robot qpos 9, object qpos 21, goal 30]
# the task set each dataset's demonstrations target (complete shares partial's four subtasks)
DATASET_TASKS: dict[str, tuple[str, ...]] = {
    "mixed": ("mixed",), "partial": ("partial",), "complete": ("partial",),
}


def observation_from_minari(obs: np.ndarray) -> np.ndarray:
    """Minari v2 observations [..., 59] -> ours [..., 30] float32 (robot qpos + object qpos)."""
    return np.asarray(obs)[..., MINARI_OBSERVATION].astype(np.float32)


def physics_from_minari(obs: np.ndarray) -> np.ndarray:
    """Minari v2 observations [..., 59] -> [..., 59] float64 [qpos 30, qvel 29] (noisy, as seen)."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.concatenate([obs[..., MINARI_OBSERVATION], obs[..., MINARI_QVEL]], axis=-1)


def observation_from_d4rl(obs: np.ndarray) -> np.ndarray:
    """D4RL v0 observations [..., 60] -> ours [..., 30] float32 (the goal half is dropped)."""
    return np.asarray(obs)[..., :NQ].astype(np.float32)


def default_tasks(dataset: str) -> tuple[str, ...]:
    """The task set(s) a run on ``dataset`` evaluates by default: its own set, else both."""
    return DATASET_TASKS.get(dataset, SPEC.tasks)


def goal_observation(task: str, reference_obs: np.ndarray) -> np.ndarray:
    """The goal observation [30] of task set ``task``.

    Robot dims from ``reference_obs`` [30] (a dataset state, as HILP/BREEZE), object dims 0
    except the task's elements, which are set to their goal values.
    """
    if task not in TASK_SETS:
        raise UserError(f"unknown kitchen task {task!r}; known: {', '.join(TASK_SETS)}")
    reference = np.asarray(reference_obs, dtype=np.float32)
    if reference.shape != (SPEC.obs_dim,):
        raise ValueError(f"reference observation has shape {reference.shape}, expected (30,)")
    goal = np.zeros(SPEC.obs_dim, np.float32)
    goal[:ROBOT_DIM] = reference[:ROBOT_DIM]
    for element in TASK_SETS[task]:
        goal[list(ELEMENT_INDICES[element])] = ELEMENT_GOALS[element]
    return goal


def completed(qpos: np.ndarray, task: str) -> np.ndarray:
    """[..., 4] bool: which of ``task``'s subtasks are done in positions ``qpos`` [..., >=30]."""
    qpos = np.asarray(qpos, dtype=np.float64)
    done = [np.linalg.norm(qpos[..., list(ELEMENT_INDICES[e])] - np.asarray(ELEMENT_GOALS[e]),
                           axis=-1) < SUCCESS_THRESHOLD for e in TASK_SETS[task]]
    return np.stack(done, axis=-1)


def reward_inputs(physics: Any) -> np.ndarray:
    """[30] the joint positions (robot and objects) of a physics state."""
    return np.array(physics.data.qpos[:NQ])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Per task set, the number of its subtasks done in ``reward_inputs`` [30] or [n, 30].

    This is a state reward (the Minari v2 datasets' ``rewards``); the env's online reward counts
    each subtask once, at the step it is first done.
    """
    return {task: completed(inputs, task).sum(axis=-1).astype(np.float32) for task in TASK_SETS}


def task_rewards(physics: Any) -> dict[str, float]:
    """Every task set's state reward from a physics."""
    rewards = rewards_from_inputs(reward_inputs(physics))
    return {task: float(value) for task, value in rewards.items()}


def _kitchen_env_class() -> type:
    """gymnasium-robotics' KitchenEnv, imported on first use (its import prints a notice)."""
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv
    except ImportError as err:
        raise UserError(f"domain kitchen needs gymnasium-robotics ({err}); install it with "
                        f"`pip install gymnasium-robotics==1.4.2` (with mujoco==3.3.7)") from err
    return KitchenEnv


def model_path() -> Path:
    """The kitchen MJCF file shipped with gymnasium-robotics."""
    import gymnasium_robotics.envs.franka_kitchen.franka_env as franka_env  # noqa: PLC0415

    return (Path(franka_env.__file__).parent / ".." / "assets" / "kitchen_franka"
            / "kitchen_assets" / "kitchen_env_model.xml").resolve()


class KitchenPhysics:
    """The physics interface the harness uses (``data``, ``get_state``, ``set_state``,
    ``forward``) over a MuJoCo model and data."""

    def __init__(self, model: Any, data: Any):
        self.model = model
        self.data = data

    def get_state(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float64)

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        self.data.qpos[:] = state[:NQ]
        self.data.qvel[:] = state[NQ:NQ + NV]

    def forward(self) -> None:
        import mujoco  # noqa: PLC0415

        mujoco.mj_forward(self.model, self.data)


def make_physics() -> KitchenPhysics:
    """A physics for relabeling, compiled from the kitchen model (no env, no noise)."""
    import mujoco  # noqa: PLC0415

    _kitchen_env_class()  # the same import checks and message as make_env
    model = mujoco.MjModel.from_xml_path(str(model_path()))
    return KitchenPhysics(model, mujoco.MjData(model))


class KitchenDomainEnv(DomainEnv):
    """FrankaKitchen-v1 for one task set with the harness conventions (see the module doc)."""

    def __init__(self, task: str, seed: int):
        self._env = _kitchen_env_class()(tasks_to_complete=list(TASK_SETS[task]))
        self.spec = SPEC
        self._obs_keys = None
        self._low = -np.ones(SPEC.action_dim)
        self._high = np.ones(SPEC.action_dim)  # the env's own range: scale_action only clips
        self._seed: int | None = seed
        self._steps = 0

    @property
    def physics(self) -> KitchenPhysics:
        return KitchenPhysics(self._env.model, self._env.data)

    @staticmethod
    def _observation(obs: dict[str, Any]) -> np.ndarray:
        return observation_from_minari(obs["observation"])

    def reseed(self, seed: int) -> None:
        """The next ``reset`` seeds the env with ``seed`` (as a new env's first reset does)."""
        self._seed = seed

    def reset(self) -> np.ndarray:
        # The first reset seeds the env (its observation noise); later ones continue its RNG.
        obs, _ = self._env.reset(seed=self._seed)
        self._seed = None
        self._steps = 0
        return self._observation(obs)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        obs, reward, terminated, truncated, _ = self._env.step(self.scale_action(action))
        self._steps += 1
        done = bool(terminated or truncated) or self._steps >= SPEC.episode_length
        return self._observation(obs), float(reward), done

    def physics_state(self) -> np.ndarray:
        return self.physics.get_state()


def make_env(task: str, seed: int) -> KitchenDomainEnv:
    return KitchenDomainEnv(task, seed)
