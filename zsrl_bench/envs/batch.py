"""Evaluation environments stepped together: built once, reseeded per episode, a lean step path.

:class:`EnvBatch` holds E environments of one domain (one per evaluation episode slot). Each
``reset(seeds)`` reseeds every environment's task RNG and resets it through dm_control, so an
episode depends only on its seed: a batch reused across evaluations gives the same episodes as
fresh environments. For the DMC domains (walker, quadruped, jaco, point_mass_maze, cheetah,
cartpole), ``step`` skips dm_control's per-step
Python (TimeStep, observation dicts or composer observables, named indexing, flattening) and
calls MuJoCo directly, in the order dm_control's ``Physics.step`` does (``mj_step2``, ``mj_step``
for the remaining substeps, ``mj_step1``; composer: one such step per substep), then reads
observations and reward inputs from MjData with index arrays computed once, and evaluates the
domain's vectorised reward function for all environments at once. The results equal
dm_control's (tests/test_env_batch.py). Kitchen (gymnasium) steps through its own ``step``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from zsrl_bench.envs.base import DomainEnv
from zsrl_bench.envs.cartpole import POLE


@dataclass(frozen=True)
class Gather:
    """Values picked from one MjData array: ``getattr(data, field).ravel()[index]``, then
    ``transform`` (e.g. arcsinh) when given."""

    field: str
    index: np.ndarray
    transform: Callable[[np.ndarray], np.ndarray] | None = None


def _flat(model_array_shape: tuple[int, ...], rows: Any, cols: Any) -> np.ndarray:
    grid = np.zeros(model_array_shape, dtype=bool)
    grid[rows, cols] = True
    return np.flatnonzero(grid)


def _sensor_index(model: mujoco.MjModel, sensor_ids: Sequence[int]) -> np.ndarray:
    return np.concatenate([np.arange(model.sensor_adr[i], model.sensor_adr[i] + model.sensor_dim[i])
                           for i in sensor_ids]).astype(np.int64)


def _walker(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """dm_control walker: orientations (xmat xx, xz of every body but the world), torso height,
    qvel; reward inputs as ``walker.reward_inputs``."""
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    velocimeter = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "torso_subtreelinvel")
    obs = [Gather("xmat", _flat((model.nbody, 9), slice(1, None), [0, 2])),
           Gather("xpos", np.array([torso * 3 + 2])),
           Gather("qvel", np.arange(model.nv))]
    rewards = [Gather("xpos", np.array([torso * 3 + 2])), Gather("xmat", np.array([torso * 9 + 8])),
               Gather("sensordata", np.array([model.sensor_adr[velocimeter]])),
               Gather("subtree_angmom", np.array([torso * 3 + 1]))]
    return obs, rewards


def _quadruped(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """dm_control quadruped (``_common_observations``): egocentric state (hinge qpos, hinge qvel,
    act), torso velocity, torso upright, IMU (gyro, accelerometer), arcsinh(force, torque)."""
    hinges = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    velocimeter = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "velocimeter")
    types = model.sensor_type
    imu = np.flatnonzero(np.isin(types, [mujoco.mjtSensor.mjSENS_GYRO,
                                         mujoco.mjtSensor.mjSENS_ACCELEROMETER]))
    force = np.flatnonzero(np.isin(types, [mujoco.mjtSensor.mjSENS_FORCE,
                                           mujoco.mjtSensor.mjSENS_TORQUE]))
    obs = [Gather("qpos", model.jnt_qposadr[hinges].astype(np.int64)),
           Gather("qvel", model.jnt_dofadr[hinges].astype(np.int64)),
           Gather("act", np.arange(model.na)),
           Gather("sensordata", _sensor_index(model, [velocimeter])),
           Gather("xmat", np.array([torso * 9 + 8])),
           Gather("sensordata", _sensor_index(model, imu)),
           Gather("sensordata", _sensor_index(model, force), np.arcsinh)]
    rewards = [Gather("xmat", np.array([torso * 9 + 8])),
               Gather("sensordata", np.array([model.sensor_adr[velocimeter]])),
               Gather("subtree_com", np.array([torso * 3 + 2]))]
    return obs, rewards


def _jaco(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """dm_control's Jaco observables (PERFECT_FEATURES, ``jaco.OBS_KEYS`` order): arm joints as
    (sin, cos) pairs, arm torques projected on the joint axes (symmetric-log scaled), arm joint
    velocities, hand joint positions and velocities, pinch site position and rotation matrix;
    reward input: the pinch site position."""
    task, physics = env._env.task, env.physics
    arm = physics.bind(task._arm.joints).element_id
    hand = physics.bind(task._hand.joints).element_id
    torque = physics.bind(task._arm.joint_torque_sensors).element_id
    site = int(physics.bind(task._hand.pinch_site).element_id)
    axes = model.jnt_axis[arm].copy()

    def sin_cos(q: np.ndarray) -> np.ndarray:
        return np.stack([np.sin(q), np.cos(q)], -1).ravel()

    def about_axes(t: np.ndarray) -> np.ndarray:
        # PERFECT_FEATURES corrupts force/torque readings with a symmetric log: sign(x) log1p|x|
        torques = np.einsum("ij,ij->i", t.reshape(-1, 3), axes)
        return np.sign(torques) * np.log1p(abs(torques))

    obs = [Gather("qpos", model.jnt_qposadr[arm].astype(np.int64), sin_cos),
           Gather("sensordata", _sensor_index(model, torque), about_axes),
           Gather("qvel", model.jnt_dofadr[arm].astype(np.int64)),
           Gather("qpos", model.jnt_qposadr[hand].astype(np.int64)),
           Gather("qvel", model.jnt_dofadr[hand].astype(np.int64)),
           Gather("site_xpos", np.arange(site * 3, site * 3 + 3)),
           Gather("site_xmat", np.arange(site * 9, site * 9 + 9))]
    return obs, [Gather("site_xpos", np.arange(site * 3, site * 3 + 3))]


def _point_mass_maze(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """ExORL's maze: position (qpos), velocity (qvel); reward inputs as
    ``point_mass_maze.reward_inputs``: the mass's geom position, the controls, the velocity."""
    mass = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pointmass")
    obs = [Gather("qpos", np.arange(model.nq)), Gather("qvel", np.arange(model.nv))]
    return obs, [Gather("geom_xpos", np.arange(mass * 3, mass * 3 + 3)),
                 Gather("ctrl", np.arange(model.nu)), Gather("qvel", np.arange(model.nv))]


def _cheetah(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """dm_control cheetah: qpos without the root's x, qvel; reward inputs as
    ``cheetah.reward_inputs``."""
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    velocimeter = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "torso_subtreelinvel")
    obs = [Gather("qpos", np.arange(1, model.nq)), Gather("qvel", np.arange(model.nv))]
    return obs, [Gather("sensordata", np.array([model.sensor_adr[velocimeter]])),
                 Gather("subtree_angmom", np.array([torso * 3 + 1]))]


def _cartpole(model: mujoco.MjModel, env: DomainEnv) -> tuple[list[Gather], list[Gather]]:
    """dm_control cartpole (``bounded_position``, velocity): cart position, the pole's xmat zz
    and xz, qvel; reward inputs as ``cartpole.reward_inputs``."""
    pole = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, POLE)
    obs = [Gather("qpos", np.array([0])), Gather("xmat", np.array([pole * 9 + 8, pole * 9 + 2])),
           Gather("qvel", np.arange(model.nv))]
    return obs, [Gather("qpos", np.array([0])), Gather("xmat", np.array([pole * 9 + 8])),
                 Gather("qvel", np.array([1])), Gather("ctrl", np.array([0]))]


# domains whose envs step through MuJoCo directly: {domain: (model, an env) -> (obs, reward
# inputs)}
LEAN_DOMAINS: dict[str, Callable[[mujoco.MjModel, DomainEnv],
                                 tuple[list[Gather], list[Gather]]]] = {
    "walker": _walker, "quadruped": _quadruped, "jaco": _jaco,
    "point_mass_maze": _point_mass_maze, "cheetah": _cheetah, "cartpole": _cartpole}


def _physics_step(model: mujoco.MjModel, data: mujoco.MjData, n: int, rk4: bool) -> None:
    """dm_control's ``Physics.step(n)``: RK4 takes plain steps; Euler finishes the step begun by
    the last ``mj_step1`` (``mj_step2``), takes the other ``n - 1``, then ``mj_step1`` so that
    positions and velocities are up to date for observations and rewards."""
    if rk4:
        mujoco.mj_step(model, data, n)
    else:
        mujoco.mj_step2(model, data)
        if n > 1:
            mujoco.mj_step(model, data, n - 1)
    mujoco.mj_step1(model, data)


def _read(data: Any, gathers: list[Gather]) -> np.ndarray:
    parts = []
    for g in gathers:
        values = getattr(data, g.field).ravel()[g.index]
        parts.append(g.transform(values) if g.transform is not None else values)
    return np.concatenate(parts)


class EnvBatch:
    """E environments of one domain: ``tasks[i]`` is environment i's task.

    ``reset(seeds [E])`` -> obs [E, o] float32; ``step(actions [k, a], index [k])`` steps the
    environments ``index`` and returns (obs [k, o] float32, rewards [k] float64, done [k] bool).
    ``workers`` threads step the lean path's environments in contiguous chunks: MuJoCo releases
    the GIL, so the physics runs in parallel without processes or copies, and each environment's
    result does not depend on the chunking (the same numbers with 1 or N workers). On the lean
    path ``mujoco_pairs`` holds each environment's (MjModel, MjData), refreshed at every reset,
    and ``substeps`` its physics steps per control step.
    """

    def __init__(self, domain: str, tasks: Sequence[str], lean: bool = True, workers: int = 1,
                 reward_tasks: Sequence[str] | None = None, scale_actions: bool = True):
        from zsrl_bench.envs import get_domain, make_env

        self.domain = get_domain(domain)
        self.tasks = list(tasks)
        # the task whose reward scores each environment (replication.reward_tasks), and that
        # builds it: jaco's tasks differ in the target alone, which is not observed
        self.reward_tasks = list(reward_tasks) if reward_tasks is not None else self.tasks
        if len(self.reward_tasks) != len(self.tasks):
            raise ValueError(f"{len(self.reward_tasks)} reward tasks for {len(self.tasks)} "
                             f"environments")
        self.envs: list[DomainEnv] = [make_env(domain, task, 0) for task in self.reward_tasks]
        for env in self.envs:
            env.scale_actions = scale_actions
        self.lean = lean and domain in LEAN_DOMAINS
        self._steps = np.zeros(len(self.envs), dtype=np.int64)
        if workers < 1:
            raise ValueError(f"workers={workers}: must be >= 1")
        self.workers = workers
        self._pool = ThreadPoolExecutor(workers) if self.lean and workers > 1 else None
        if self.lean:
            self._setup_lean(domain)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __len__(self) -> int:
        return len(self.envs)

    def _setup_lean(self, domain: str) -> None:
        env = self.envs[0]
        env.reset()  # composer builds its physics at reset
        self._bind_physics()
        model = env.physics.model.ptr
        self._obs_gathers, self._reward_gathers = LEAN_DOMAINS[domain](model, env)
        self._composer = hasattr(env._env, "random_state")
        if self._composer:  # composer: one physics step per substep; done at its time limit
            self.substeps = [e._env._n_sub_steps for e in self.envs]
            self._time_limit = float(env._env._time_limit)
        else:
            self.substeps = [int(round(e._env.control_timestep() / e.physics.model.opt.timestep))
                             for e in self.envs]
        self._rk4 = model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        task_names = list(self.domain.spec.all_tasks)
        self._task_index = np.array([task_names.index(t) for t in self.reward_tasks])

    def _bind_physics(self) -> None:
        """(MjModel, MjData) of every environment, looked up once per reset, not per step."""
        self.mujoco_pairs = [(env.physics.model.ptr, env.physics.data.ptr) for env in self.envs]

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Reseed and reset every environment: obs [E, o] float32."""
        if len(seeds) != len(self.envs):
            raise ValueError(f"{len(seeds)} seeds for {len(self.envs)} environments")
        self._steps[:] = 0
        out = []
        for env, seed in zip(self.envs, seeds, strict=True):
            env.reseed(int(seed))
            out.append(env.reset())
        if self.lean:  # composer environments build a new physics at every reset
            self._bind_physics()
        return np.stack(out)

    def step(self, actions: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
        """Step environments ``index`` [k] with ``actions`` [k, a] in [-1, 1]."""
        if not self.lean:
            results = [self.envs[i].step(a) for i, a in zip(index, actions, strict=True)]
            obs, rewards, done = zip(*results, strict=True)
            return np.stack(obs), np.asarray(rewards, dtype=np.float64), np.asarray(done)
        scaled = self._controls(actions)
        index = np.asarray(index)
        if self._pool is None or len(index) < 2:
            obs, inputs = self._step_chunk(scaled, index)
        else:
            bounds = np.linspace(0, len(index), min(self.workers, len(index)) + 1).astype(int)
            chunks = list(self._pool.map(lambda ab: self._step_chunk(scaled[ab[0]:ab[1]],
                                                                     index[ab[0]:ab[1]]),
                                         zip(bounds[:-1], bounds[1:], strict=True)))
            obs = np.concatenate([c[0] for c in chunks])
            inputs = np.concatenate([c[1] for c in chunks])
        by_task = self.domain.rewards_from_inputs(inputs)
        table = np.stack([np.asarray(by_task[t], dtype=np.float64)
                          for t in self.domain.spec.all_tasks])
        rewards = table[self._task_index[index], np.arange(len(index))]
        self._steps[index] += 1
        if self._composer:  # composer ends an episode when the physics time reaches the limit
            done = np.array([self.mujoco_pairs[i][1].time >= self._time_limit for i in index])
        else:
            done = self._steps[index] >= self.domain.spec.episode_length
        return obs.astype(np.float32), rewards, done

    def start_from(self, i: int, state: np.ndarray) -> np.ndarray:
        """Put environment ``i`` (after a reset) in the stored physics ``state`` [p], derived
        quantities recomputed (``mj_forward``): its observation [o] float32 there. Its next
        ``step`` continues from that state."""
        if not self.lean:
            raise ValueError(f"start_from needs the lean stepping path; domain "
                             f"{self.domain.spec.name} has none")
        self.envs[i].physics.set_state(np.asarray(state, np.float64))
        model, data = self.mujoco_pairs[i]
        mujoco.mj_forward(model, data)
        return _read(data, self._obs_gathers).astype(np.float32)

    def _controls(self, actions: np.ndarray) -> np.ndarray:
        """Actuator controls [k, a] float64 of actions [k, a] in [-1, 1], as every environment
        of the batch makes them (``DomainEnv.controls``, broadcast over k)."""
        return self.envs[0].controls(actions)

    def resimulate(self, states: np.ndarray, actions: np.ndarray, *, stale: bool = False,
                   reset_seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """One control step from each stored physics state [n, p] with its action [n, a] (scaled
        or not, as the batch steps): (next obs [n, o] float32, {task: rewards [n] float64} for
        every task of the domain), on environment 0's physics.

        Default: set the state, recompute derived quantities (``mj_forward``), set the control,
        step; the step counter and episode end are not touched (no hidden reset).

        ``stale``: zero-shot-rl's and BREEZE's ``process_timesteps`` as it runs on a fresh
        dm_control environment, sample by sample in the given order: ``set_state`` alone (the
        step starts from the previous sample's derived quantities), then ``env.step``, which
        resets instead of stepping on the first call and on the call after each episode end
        (``control.Environment``: ``step_limit`` steps, so samples 0, limit + 1, ...; composer:
        physics time at its limit). A reset sample is the initial state the environment's RNG
        draws, seeded with ``reset_seed`` before the first reset, as a new environment with
        that seed would be; its observation and rewards are those of that state.
        """
        if not self.lean:
            raise ValueError(f"resimulate needs the lean stepping path; domain "
                             f"{self.domain.spec.name} has none")
        env = self.envs[0]
        controls = self._controls(actions)
        if stale:
            env.reseed(int(reset_seed))
        step_limit = getattr(env._env, "_step_limit", None)  # control.Environment's
        reset_next, steps = stale, 0
        obs, inputs = [], []
        for state, control in zip(np.asarray(states, np.float64), controls, strict=True):
            env.physics.set_state(state)
            if reset_next:  # env.step() returns env.reset(): the stored state is discarded
                env.reset()
                self._bind_physics()  # composer builds a new physics at reset
                data = self.mujoco_pairs[0][1]
                obs.append(_read(data, self._obs_gathers))
                inputs.append(_read(data, self._reward_gathers))
                reset_next, steps = False, 0
                continue
            if not stale:
                mujoco.mj_forward(*self.mujoco_pairs[0])
            o, r = self._step_chunk(control[None], np.array([0]))
            obs.append(o[0])
            inputs.append(r[0])
            steps += 1
            if stale:
                reset_next = (self.mujoco_pairs[0][1].time >= self._time_limit
                              if self._composer else steps >= step_limit)
        names = self.domain.spec.all_tasks
        if not obs:
            return (np.zeros((0, self.domain.spec.obs_dim), np.float32),
                    {t: np.zeros(0) for t in names})
        by_task = self.domain.rewards_from_inputs(np.stack(inputs))
        return (np.stack(obs).astype(np.float32),
                {t: np.asarray(by_task[t], dtype=np.float64) for t in names})

    def _step_chunk(self, scaled: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Physics of environments ``index`` with scaled controls [k, a]: (obs [k, o] float64,
        reward inputs [k, r])."""
        obs, inputs = [], []
        for j, i in enumerate(index):
            model, data = self.mujoco_pairs[i]
            np.copyto(data.ctrl, scaled[j])
            n = self.substeps[i]
            if self._composer:  # composer calls Physics.step() once per substep
                for _ in range(n):
                    _physics_step(model, data, 1, self._rk4)
            else:
                _physics_step(model, data, n, self._rk4)
            obs.append(_read(data, self._obs_gathers))
            inputs.append(_read(data, self._reward_gathers))
        return np.stack(obs), np.stack(inputs)
