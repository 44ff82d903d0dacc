"""Point-mass maze: ExORL's four-room maze for dm_control's point mass, with its four reach tasks.

The model is dm_control's ``point_mass.xml`` changed as ExORL's ``custom_dmc_tasks/
point_mass_maze_reach_*.xml`` change it: contacts on, two wall boxes (``maze_x``, ``maze_y``)
that split the arena into four rooms, and a target sphere that collides with nothing, placed at
the task's corner (it is not observed and touches no physics: the four task files differ only
in it). Observations are (position [2], velocity [2]); actions are the two motor controls in
[-1, 1] (the actuators' own range, so action scaling is the identity); an episode is 20 s at the
model's 0.02 s timestep, 1000 steps.

ExORL's reward (``MultiTaskPointMassMaze.get_reward``) reads ``physics.control()``:
near_target x (4 + small_control) / 5, so a relabelled state (whose control is the fresh
physics's zeros, as ExORL's ``relable_episode`` restores the state only) scores near_target.

The field's tasks (td_jepa_public ``metamotivo/envs/dmc_tasks/pointmass.py``, on a model whose
physics equals this one: its ``pointmass_nogoal.xml`` differs only in the unused target's place):
``field_reach_*``, its four reach tasks, whose near-target margin is 6 x the target size where
ExORL's is 1 x (2-D distance; the same control term); ``reach_bottom_left_long``, the bottom-left
reach with a velocity shaping along the walls while its reward is below 0.01; and ``loop``,
``square``, ``fast_slow``, which read the mass's position and velocity only. td_jepa_public
relabels a stored row with the row's own action as the control (``set_control(action)``), so the
tasks that read the control (``ACTION_CONTROL_TASKS``) are relabelled so here; ExORL's four keep
ExORL's control 0.

ExORL draws the start position from numpy's *global* RNG (``np.random.uniform``), so its
episodes depend on whatever else drew from it; here the task's own RNG draws from the same
ranges, so an episode depends on its seed alone.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base, common
from dm_control.suite import point_mass as suite_point_mass
from dm_control.suite.utils import randomizers
from dm_control.utils.rewards import tolerance

from zsrl_bench.core.domains import DOMAIN_TABLE
from zsrl_bench.core.errors import UserError
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["point_mass_maze"]

# ExORL's target of each task (x, y, z), the centre of one room
TARGETS = {"reach_top_left": (-0.15, 0.15, 0.01), "reach_top_right": (0.15, 0.15, 0.01),
           "reach_bottom_left": (-0.15, -0.15, 0.01), "reach_bottom_right": (0.15, -0.15, 0.01)}
TARGET_SIZE = 0.015
FIELD_MARGIN = 6 * TARGET_SIZE  # td_jepa_public's near-target margin
ACTION_CONTROL_TASKS = (*(f"field_{room}" for room in TARGETS), "reach_bottom_left_long")
START_X = (-0.29, -0.15)  # the episode starts in the top-left room
START_Y = (0.15, 0.29)
_TIME_LIMIT = 20.0
# ExORL's two inner walls: boxes of class "wall" along x and along y through the centre
_WALLS = {"maze_y": ("0 1 0", ".18 .02 .02"), "maze_x": ("1 0 0", ".02 .18 .02")}


def model_xml(task: str = SPEC.tasks[0]) -> str:
    """The maze's MJCF: dm_control's point-mass model with ExORL's changes (module docstring)."""
    root = ET.fromstring(suite_point_mass.get_model_and_assets()[0])
    option = root.find("option")
    for flag in list(option.findall("flag")) if option is not None else []:
        option.remove(flag)  # the maze's walls must collide: contacts stay on
    default = root.find("default")
    wall = ET.SubElement(default, "default", {"class": "wall"})
    ET.SubElement(wall, "geom", {"type": "box", "material": "site"})
    world = root.find("worldbody")
    body_index = list(world).index(world.find("body"))
    for offset, (name, (zaxis, size)) in enumerate(_WALLS.items()):
        world.insert(body_index + offset, ET.Element("geom", {
            "name": name, "class": "wall", "pos": "0 .0 .02", "zaxis": zaxis, "size": size}))
    target = world.find("geom[@name='target']")
    target.set("pos", " ".join(str(v) for v in drawn_target(task)))
    target.set("size", str(TARGET_SIZE))
    target.set("contype", "0")
    target.set("conaffinity", "0")
    return ET.tostring(root, encoding="unicode")


def drawn_target(task: str) -> tuple[float, float, float]:
    """Where the (collision-free, unobserved) target sphere is drawn for ``task``: its room's
    centre for a reach task, off the arena for the field's path tasks (td_jepa_public's
    ``pointmass_nogoal.xml`` puts it at (-1, -1))."""
    room = task.removeprefix("field_").removesuffix("_long")
    return TARGETS.get(room, (-1.0, -1.0, 0.01))


def goal_observation(task: str, reference_obs: np.ndarray | None = None) -> np.ndarray:
    """The goal observation [4] of ``task``: at its target, at rest (zero-shot-rl's ``GOALS``),
    for ``z_from_goal=true``; ``reference_obs`` is not needed (the state is fully observed).
    The field's path tasks (loop, square, fast_slow) have no goal state: one line."""
    room = task.removeprefix("field_").removesuffix("_long")
    if room not in TARGETS:
        raise UserError(f"task {task} has no goal state: z_from_goal=true applies to the maze's "
                        f"reach tasks; drop it or the task")
    return np.array([*TARGETS[room][:2], 0.0, 0.0], dtype=np.float32)


def reward_inputs(physics: Any) -> np.ndarray:
    """[7] what the rewards read: the mass's position (geom_xpos [3]), the controls [2] and the
    velocity (qvel [2])."""
    data, model = physics.data, physics.model
    mass = model.name2id("pointmass", "geom")
    return np.concatenate([data.geom_xpos[mass], data.ctrl, data.qvel])


def with_control(inputs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``reward_inputs`` [n, 7] with the controls replaced by ``actions`` [n, 2] (in [-1, 1]:
    the actuators' range), as td_jepa_public relabels its tasks."""
    out = np.array(inputs, dtype=np.float64, copy=True)
    out[..., 3:5] = actions
    return out


def _linear(value: Any, low: float, high: float, margin: float = 0.01) -> Any:
    return tolerance(value, bounds=(low, high), margin=margin, value_at_margin=0,
                     sigmoid="linear")


def _one_side(*sides: Any) -> Any:
    """1 where at most one of the boolean regions holds (td_jepa_public gives 0 in corners)."""
    return (sum(np.asarray(s, dtype=np.int64) for s in sides) <= 1).astype(np.float64)


def _field_rewards(position: np.ndarray, velocity: np.ndarray, small_control: Any
                   ) -> dict[str, Any]:
    """td_jepa_public's point-mass tasks (module doc), term by term, vectorised."""
    x, y = position[..., 0], position[..., 1]
    vx, vy = velocity[..., 0], velocity[..., 1]
    out = {}
    for room, target in TARGETS.items():
        distance = np.linalg.norm(np.asarray(target[:2]) - position[..., :2], axis=-1)
        near = tolerance(distance, bounds=(0, TARGET_SIZE), margin=FIELD_MARGIN)
        out[f"field_{room}"] = near * small_control
    up, right, left, down = y > 0.15, x > 0.15, x < -0.15, y < -0.15
    shaped = (np.clip(vx, -0.1, 0.1) * up * np.where(vx >= 0, 5, 100)
              - np.clip(vy, -0.1, 0.1) * right * np.where(vy <= 0, 5, 100)
              + np.clip(vy, -0.1, 0.1) * left * np.where(vy >= 0, 5, 100)
              - np.clip(vx, -0.1, 0.1) * down * np.where(vx <= 0, 5, 100))
    base = out["field_reach_bottom_left"]
    out["reach_bottom_left_long"] = np.where(base < 0.01, shaped * _one_side(up, right, left, down),
                                             base)
    up, right, left, down = y > 0.2, x > 0.2, x < -0.2, y < -0.2
    out["square"] = _one_side(up, right, left, down) * (
        np.abs(np.clip(vx, 0, 0.1) * 10 * up) + np.abs(np.clip(vy, -0.1, 0) * 10 * right)
        + np.abs(np.clip(vy, 0, 0.1) * 10 * left) + np.abs(np.clip(vx, -0.1, 0) * 10 * down))
    up, right = (y > 0.2) & (y < 0.28), (x > 0.2) & (x < 0.28)
    left, down = (x < -0.2) & (x > -0.28), (y < -0.2) & (y > -0.28)
    out["fast_slow"] = _one_side(up, right, left, down) * (
        _linear(vx, -0.05, -0.04) * up + _linear(vy, 0.09, 0.1) * right
        + _linear(vy, -0.1, -0.09) * left + _linear(vx, 0.04, 0.05) * down)
    # loop: by quadrant, a velocity band and the distance to the quadrant's diagonal line
    right_half, top = x > 0, y >= 0
    vx_rew = np.where(top, _linear(vx, 0.06, 0.1), _linear(vx, -0.1, -0.06))
    vy_rew = np.where(right_half, _linear(vy, -0.1, -0.06), _linear(vy, 0.06, 0.1))
    a = np.where(right_half == top, -1.0, 1.0)
    c = np.where(top, 0.24, -0.24)
    distance = np.abs(a * x - y + c) / np.sqrt(2)
    out["loop"] = (_linear(distance, 0, 0.02, margin=0.02) + vx_rew + vy_rew) / 3
    return out


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [7], or a stack of them [n, 7] (vectorised)."""
    inputs = np.asarray(inputs)
    position, controls, velocity = inputs[..., :3], inputs[..., 3:5], inputs[..., 5:7]
    control_reward = tolerance(controls, margin=1, value_at_margin=0,
                               sigmoid="quadratic").mean(axis=-1)
    small_control = (control_reward + 4) / 5
    out = {}
    for task, target in TARGETS.items():
        distance = np.linalg.norm(np.asarray(target) - position, axis=-1)
        near_target = tolerance(distance, bounds=(0, TARGET_SIZE), margin=TARGET_SIZE)
        out[task] = near_target * small_control
    return {**out, **_field_rewards(position, velocity, small_control)}


def task_rewards(physics: Any) -> dict[str, float]:
    """Every maze task's reward from a physics whose derived quantities are up to date."""
    return {task: float(v) for task, v in rewards_from_inputs(reward_inputs(physics)).items()}


class _MazeTask(RewardTask, base.Task):
    """ExORL's ``MultiTaskPointMassMaze``: start in the top-left room, observe position and
    velocity, our reward function."""

    reward_fn = staticmethod(task_rewards)

    def __init__(self, task: str, random: Any = None):
        super().__init__(random=random)
        self.task_name = task

    def initialize_episode(self, physics: Any) -> None:
        randomizers.randomize_limited_and_rotational_joints(physics, self.random)
        physics.data.qpos[0] = self.random.uniform(*START_X)
        physics.data.qpos[1] = self.random.uniform(*START_Y)
        super().initialize_episode(physics)

    def get_observation(self, physics: Any) -> dict[str, np.ndarray]:
        return {"position": physics.position(), "velocity": physics.velocity()}


def make_physics(task: str = SPEC.tasks[0]) -> Any:
    return dm_mujoco.Physics.from_xml_string(model_xml(task), common.ASSETS)


def make_env(task: str, seed: int) -> DomainEnv:
    env = control.Environment(make_physics(task), _MazeTask(task, random=seed),
                              time_limit=_TIME_LIMIT)
    return DomainEnv(env, SPEC)
