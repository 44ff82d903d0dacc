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
from zsrl_bench.envs.base import DomainEnv, RewardTask

SPEC = DOMAIN_TABLE["point_mass_maze"]

# ExORL's target of each task (x, y, z), the centre of one room
TARGETS = {"reach_top_left": (-0.15, 0.15, 0.01), "reach_top_right": (0.15, 0.15, 0.01),
           "reach_bottom_left": (-0.15, -0.15, 0.01), "reach_bottom_right": (0.15, -0.15, 0.01)}
TARGET_SIZE = 0.015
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
    target.set("pos", " ".join(str(v) for v in TARGETS[task]))
    target.set("size", str(TARGET_SIZE))
    target.set("contype", "0")
    target.set("conaffinity", "0")
    return ET.tostring(root, encoding="unicode")


def goal_observation(task: str, reference_obs: np.ndarray | None = None) -> np.ndarray:
    """The goal observation [4] of ``task``: at its target, at rest (zero-shot-rl's ``GOALS``),
    for ``z_from_goal=true``; ``reference_obs`` is not needed (the state is fully observed)."""
    return np.array([*TARGETS[task][:2], 0.0, 0.0], dtype=np.float32)


def reward_inputs(physics: Any) -> np.ndarray:
    """[5] what the rewards read: the mass's position (geom_xpos [3]) and the controls [2]."""
    data, model = physics.data, physics.model
    mass = model.name2id("pointmass", "geom")
    return np.concatenate([data.geom_xpos[mass], data.ctrl])


def rewards_from_inputs(inputs: np.ndarray) -> dict[str, Any]:
    """Every task's reward from ``reward_inputs`` [5], or a stack of them [n, 5] (vectorised)."""
    inputs = np.asarray(inputs)
    position, controls = inputs[..., :3], inputs[..., 3:]
    control_reward = tolerance(controls, margin=1, value_at_margin=0,
                               sigmoid="quadratic").mean(axis=-1)
    small_control = (control_reward + 4) / 5
    out = {}
    for task, target in TARGETS.items():
        distance = np.linalg.norm(np.asarray(target) - position, axis=-1)
        near_target = tolerance(distance, bounds=(0, TARGET_SIZE), margin=TARGET_SIZE)
        out[task] = near_target * small_control
    return out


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
