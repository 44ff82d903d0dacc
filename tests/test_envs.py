"""Domain rewards against dm_control's own tasks and hand computations; env facts and scaling."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from dm_control import suite
from dm_control.suite import quadruped as suite_quadruped
from dm_control.suite import walker as suite_walker

from zsrl_bench.data.relabel import PhysicsRewarder
from zsrl_bench.envs import get_domain, jaco, make_env, quadruped, walker

INF = float("inf")


# Independent re-implementations of dm_control's tolerance for the two sigmoids the tasks use.
def linear_tol(x: float, lower: float, upper: float, margin: float, value_at_margin: float
               ) -> float:
    if lower <= x <= upper:
        return 1.0
    distance = (lower - x if x < lower else x - upper) / margin
    scaled = distance * (1.0 - value_at_margin)
    return 1.0 - scaled if scaled < 1.0 else 0.0


def gaussian_tol(x: float, lower: float, upper: float, margin: float,
                 value_at_margin: float = 0.1) -> float:
    if lower <= x <= upper:
        return 1.0
    distance = (lower - x if x < lower else x - upper) / margin
    # exp(-(d * sqrt(-2 ln v))^2 / 2) = v ** (d^2)
    return value_at_margin ** (distance * distance)


def test_tolerance_helpers_match_known_points():
    assert linear_tol(0.5, 1.0, INF, 1.0, 0.5) == pytest.approx(0.75)
    assert linear_tol(0.0, 1.0, INF, 1.0, 0.5) == pytest.approx(0.5)
    assert linear_tol(-1.0, 1.0, INF, 2.0, 0.0) == 0.0
    assert gaussian_tol(0.6, 1.2, INF, 0.6) == pytest.approx(0.1)
    assert gaussian_tol(0.1, 0.0, 0.05, 0.05) == pytest.approx(0.1)


def random_rollout_physics(domain: str, task: str, steps: int, seed: int = 0):
    """Yield a suite env's physics after each of ``steps`` uniform random actions."""
    env = suite.load(domain, task, task_kwargs={"random": seed})
    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    env.reset()
    for _ in range(steps):
        time_step = env.step(rng.uniform(spec.minimum, spec.maximum))
        if time_step.last():
            env.reset()
        yield env.physics


# ----------------------------------------------------------------------------------------------
# Suite tasks: equal to dm_control's own reward on the same states.

def test_walker_suite_tasks_equal_dm_control_reward():
    suite_tasks = {"stand": suite_walker.PlanarWalker(move_speed=0),
                   "walk": suite_walker.PlanarWalker(move_speed=1),
                   "run": suite_walker.PlanarWalker(move_speed=8)}
    seen = {task: [] for task in suite_tasks}
    for physics in random_rollout_physics("walker", "walk", 200):
        ours = walker.task_rewards(physics)
        for task, dm_task in suite_tasks.items():
            expected = dm_task.get_reward(physics)
            assert ours[task] == pytest.approx(expected, abs=1e-12), task
            seen[task].append(expected)
    # The states are varied: rewards are not constant.
    for task, values in seen.items():
        assert np.ptp(values) > 0.05, task


def test_walker_suite_tasks_equal_dm_control_reward_when_moving_fast():
    physics = walker.make_physics()
    dm_run, dm_walk = suite_walker.PlanarWalker(move_speed=8), suite_walker.PlanarWalker(1)
    runs = []
    for vx in (0.0, 0.6, 2.0, 5.0, 9.0):
        state = np.zeros(18)
        state[9 + 1] = vx  # rootx velocity
        physics.set_state(state)
        physics.forward()
        ours = walker.task_rewards(physics)
        assert ours["run"] == pytest.approx(dm_run.get_reward(physics), abs=1e-12)
        assert ours["walk"] == pytest.approx(dm_walk.get_reward(physics), abs=1e-12)
        runs.append(ours["run"])
    assert runs[-1] == pytest.approx(1.0)  # standing upright at 9 m/s > 8 m/s
    assert 0.2 < runs[2] < runs[3] < 1.0


def test_quadruped_suite_tasks_equal_dm_control_reward():
    suite_tasks = {"walk": suite_quadruped.Move(desired_speed=0.5),
                   "run": suite_quadruped.Move(desired_speed=5)}
    seen = {task: [] for task in suite_tasks}
    for physics in random_rollout_physics("quadruped", "walk", 200):
        ours = quadruped.task_rewards(physics)
        for task, dm_task in suite_tasks.items():
            expected = dm_task.get_reward(physics)
            assert ours[task] == pytest.approx(expected, abs=1e-12), task
            seen[task].append(expected)
    for task, values in seen.items():
        assert np.ptp(values) > 0.05, task


# ----------------------------------------------------------------------------------------------
# Custom tasks: equal to the formula, computed by hand on constructed states.

def walker_hand_rewards(physics) -> dict[str, float]:
    torso = physics.model.name2id("torso", "body")
    height = physics.data.xpos[torso, 2]
    zz = physics.data.xmat[torso].reshape(3, 3)[2, 2]
    angmom_y = physics.data.subtree_angmom[torso, 1]
    stand = (3.0 * gaussian_tol(height, 1.2, INF, 0.6) + (1.0 + zz) / 2.0) / 4.0
    spin = linear_tol(angmom_y, 5.0, INF, 5.0, 0.0)
    return {"stand": stand, "flip": stand * (5.0 * spin + 1.0) / 6.0, "spin": spin}


@pytest.mark.parametrize(("rootz", "rooty", "rooty_vel", "expect_flip", "expect_spin"), [
    (0.0, 0.0, 5.0, 1.0, 1.0),  # upright at 1.3 m, angular momentum ~36 >= 5
    (0.0, 0.0, -3.0, 1.0 / 6.0, 0.0),  # spinning backwards: spin 0, flip = stand / 6
    (0.0, 0.0, 0.5, None, None),  # angular momentum ~3.6: spin in (0, 1)
    (-0.5, 0.0, 0.3, None, None),  # torso at 0.8 m: standing in (0, 1)
    (-0.4, math.pi, 1.0, None, None),  # upside down: upright 0
    (-0.2, 0.7, 2.0, None, None),  # tilted
])
def test_walker_flip_equals_hand_computation(rootz, rooty, rooty_vel, expect_flip, expect_spin):
    physics = walker.make_physics()
    state = np.zeros(18)
    state[0], state[2], state[9 + 2] = rootz, rooty, rooty_vel
    physics.set_state(state)
    physics.forward()
    ours = walker.task_rewards(physics)
    hand = walker_hand_rewards(physics)
    assert ours["flip"] == pytest.approx(hand["flip"], abs=1e-12)
    assert ours["stand"] == pytest.approx(hand["stand"], abs=1e-12)
    if expect_flip is not None:
        assert ours["flip"] == pytest.approx(expect_flip, abs=1e-9)
        assert hand["spin"] == expect_spin
    else:
        assert 0.0 < ours["flip"] < 1.0


def test_walker_flip_near_zero_when_fallen_upside_down():
    physics = walker.make_physics()
    state = np.zeros(18)
    state[0], state[2], state[9 + 2] = -1.3, math.pi, -2.0  # torso on the ground, upside down
    physics.set_state(state)
    physics.forward()
    hand = walker_hand_rewards(physics)
    ours = walker.task_rewards(physics)
    # standing = 0.1 ** (1.2 / 0.6) ** 2 = 1e-4, upright = 0, spin = 0: flip = 3e-4 / 4 / 6
    assert hand["spin"] == 0.0
    assert ours["stand"] == pytest.approx(0.75e-4, rel=1e-3)
    assert ours["flip"] == pytest.approx(hand["flip"], abs=1e-15)
    assert ours["flip"] == pytest.approx(0.75e-4 / 6, rel=1e-3)


def test_walker_flip_spin_is_linear_in_angular_momentum():
    physics = walker.make_physics()
    state = np.zeros(18)
    state[9 + 2] = 0.5
    physics.set_state(state)
    physics.forward()
    angmom = physics.data.subtree_angmom[physics.model.name2id("torso", "body"), 1]
    assert 0.0 < angmom < 5.0
    spin = angmom / 5.0  # 1 - (5 - L) / 5 with value_at_margin 0; standing upright: stand = 1
    assert walker.task_rewards(physics)["flip"] == pytest.approx((5.0 * spin + 1.0) / 6.0)


def quadruped_state(z: float, quat: tuple[float, float, float, float]) -> np.ndarray:
    state = np.zeros(57)
    state[2] = z
    state[3:7] = quat
    return state


@pytest.mark.parametrize(("z", "tilt", "expect_stand", "expect_jump"), [
    (1.6, 0.0, 1.0, 1.0),  # upright, centre of mass above 1 m
    (0.57, 0.0, 1.0, None),  # upright on the floor: jump in (0, 1)
    (1.6, math.pi, 0.0, 0.0),  # upside down: upright 0
    (0.8, math.pi / 3, 0.75, None),  # zz = cos 60 deg = 0.5: upright 1 - 0.5 / 2
    (0.3, 2.0, None, None),
])
def test_quadruped_stand_jump_equal_hand_computation(z, tilt, expect_stand, expect_jump):
    physics = quadruped.make_physics()
    physics.set_state(quadruped_state(z, (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)))
    physics.forward()
    torso = physics.model.name2id("torso", "body")
    zz = physics.data.xmat[torso].reshape(3, 3)[2, 2]
    com_z = physics.data.subtree_com[torso, 2]
    upright = linear_tol(zz, 1.0, INF, 2.0, 0.0)
    jump = upright * linear_tol(com_z, 1.0, INF, 1.0, 0.5)
    ours = quadruped.task_rewards(physics)
    assert ours["stand"] == pytest.approx(upright, abs=1e-9)
    assert ours["jump"] == pytest.approx(jump, abs=1e-9)
    if expect_stand is not None:
        assert ours["stand"] == pytest.approx(expect_stand, abs=1e-9)
    if expect_jump is not None:
        assert ours["jump"] == pytest.approx(expect_jump, abs=1e-9)
    else:
        assert 0.0 < ours["jump"] < 1.0


# URLB custom_dmc_tasks/jaco.py targets, written out independently of zsrl_bench.envs.jaco
JACO_TARGETS = {
    "reach_top_left": (-0.09, 0.09, 0.001), "reach_top_right": (0.09, 0.09, 0.001),
    "reach_bottom_left": (-0.09, -0.09, 0.001), "reach_bottom_right": (0.09, -0.09, 0.001),
}


def jaco_place_tcp(physics, point: np.ndarray) -> None:
    """Move the arm (6 joints) so the pinch site sits at ``point`` (damped least squares IK)."""
    model, data = physics.model.ptr, physics.data.ptr
    site = physics.model.name2id("jaco_arm/jaco_hand/pinchsite", "site")
    qpos = np.zeros(model.nq)
    qpos[1], qpos[2] = 0.5, 1.0  # away from the straight-arm singularity
    jac = np.zeros((3, model.nv))
    for _ in range(200):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err = point - data.site_xpos[site]
        if np.linalg.norm(err) < 1e-9:
            break
        mujoco.mj_jacSite(model, data, jac, None, site)
        j = jac[:, :6]
        qpos[:6] += j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(3), err)
    physics.set_state(np.concatenate([qpos, np.zeros(model.nv)]))
    physics.forward()
    assert np.linalg.norm(physics.data.site_xpos[site] - point) < 1e-6


def jaco_hand_rewards(physics) -> dict[str, float]:
    tcp = physics.data.site_xpos[physics.model.name2id("jaco_arm/jaco_hand/pinchsite", "site")]
    return {task: gaussian_tol(float(np.linalg.norm(tcp - np.array(target))), 0.0, 0.05, 0.05)
            for task, target in JACO_TARGETS.items()}


@pytest.mark.parametrize("task", list(JACO_TARGETS))
@pytest.mark.parametrize(("offset", "expected"), [
    ((0.0, 0.0, 0.0), 1.0),  # on the target
    ((0.03, 0.0, 0.02), 1.0),  # within the 5 cm radius
    ((0.0, 0.0, 0.075), 0.1 ** 0.25),  # 2.5 cm outside: d = 0.5 margins
    ((0.0, 0.0, 0.1), 0.1),  # one margin outside
    ((0.0, 0.0, 0.45), 0.0),  # far away (0.1 ** 64 rounds to ~0)
])
def test_jaco_reach_equals_hand_computation(task, offset, expected):
    physics = jaco.make_physics()
    jaco_place_tcp(physics, np.array(JACO_TARGETS[task]) + np.array(offset))
    ours = jaco.task_rewards(physics)
    hand = jaco_hand_rewards(physics)
    for name in JACO_TARGETS:
        assert ours[name] == pytest.approx(hand[name], rel=1e-6, abs=1e-12), name
    assert ours[task] == pytest.approx(expected, rel=1e-6, abs=1e-12)
    if offset == (0.0, 0.0, 0.0):
        # The other targets are 18 cm (or 25 cm) away: far below the reached task's reward.
        assert all(ours[other] < 1e-6 for other in JACO_TARGETS if other != task)


# ----------------------------------------------------------------------------------------------
# Env facts.

@pytest.mark.parametrize(("domain", "obs_dim", "action_dim", "physics_dim", "length"), [
    ("walker", 24, 6, 18, 1000), ("quadruped", 78, 12, 57, 1000), ("jaco", 42, 9, 18, 250),
])
def test_env_dims_and_episode_length(domain, obs_dim, action_dim, physics_dim, length):
    spec = get_domain(domain).spec
    assert (spec.obs_dim, spec.action_dim, spec.physics_dim, spec.episode_length) == (
        obs_dim, action_dim, physics_dim, length)
    env = make_env(domain, spec.tasks[0], seed=3)
    obs = env.reset()
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32
    assert env.physics_state().shape == (physics_dim,)
    assert env.physics_state().dtype == np.float64
    assert get_domain(domain).make_physics().get_state().shape == (physics_dim,)
    rng = np.random.default_rng(0)
    steps, done = 0, False
    while not done:
        obs, reward, done = env.step(rng.uniform(-1, 1, action_dim))
        steps += 1
        assert obs.shape == (obs_dim,) and obs.dtype == np.float32
        assert 0.0 <= reward <= 1.0
        assert steps <= length
    assert steps == length


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_action_scaling_maps_unit_box_to_actuator_range(domain):
    spec = get_domain(domain).spec
    env = make_env(domain, spec.tasks[0], seed=0)
    env.reset()
    ctrlrange = np.asarray(env.physics.model.actuator_ctrlrange)
    low, high = ctrlrange[:, 0], ctrlrange[:, 1]
    ones = np.ones(spec.action_dim)
    np.testing.assert_allclose(env.scale_action(-ones), low)
    np.testing.assert_allclose(env.scale_action(ones), high)
    np.testing.assert_allclose(env.scale_action(0 * ones), (low + high) / 2)
    np.testing.assert_allclose(env.scale_action(3 * ones), high)  # clipped
    # The env applies the scaled action to the actuators.
    action = np.linspace(-1, 1, spec.action_dim)
    env.step(action)
    np.testing.assert_allclose(np.asarray(env.physics.data.ctrl), env.scale_action(action))


def test_quadruped_actuator_ranges_are_not_unit():
    env = make_env("quadruped", "walk", seed=0)
    env.reset()
    ctrlrange = np.asarray(env.physics.model.actuator_ctrlrange)
    assert ctrlrange.max() == pytest.approx(1.1) and ctrlrange.min() == pytest.approx(-1.0)
    assert np.any(np.isclose(ctrlrange, 0.8))
    np.testing.assert_allclose(env.scale_action(np.ones(12)), ctrlrange[:, 1])
    assert not np.allclose(env.scale_action(np.ones(12)), np.ones(12))


# ----------------------------------------------------------------------------------------------
# Online rewards of every task equal the rewards computed from the visited physics states.

@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_every_task_online_reward_equals_physics_reward(domain):
    spec = get_domain(domain).spec
    rewarder = PhysicsRewarder(domain)
    for i, task in enumerate(spec.tasks):
        env = make_env(domain, task, seed=i)
        env.reset()
        rng = np.random.default_rng(i)
        states, rewards = [], []
        for _ in range(60):
            _, reward, _ = env.step(rng.uniform(-1, 1, spec.action_dim))
            states.append(env.physics_state())
            rewards.append(reward)
        relabeled = rewarder(np.stack(states), [task])[task]
        np.testing.assert_allclose(relabeled, np.float32(rewards), atol=1e-6, err_msg=task)


def test_one_domain_table_free_of_torch_and_mujoco() -> None:
    """The domain table serves help, config checks, downloads, replication rules and the
    report's normalisers without importing a simulator or torch; each domain's SPEC is its row."""
    import subprocess
    import sys

    from zsrl_bench.core.domains import DMC_DOMAINS, DOMAIN_TABLE
    from zsrl_bench.data.download import EXORL_DOMAINS
    from zsrl_bench.envs import DOMAINS
    from zsrl_bench.training.config import DOMAIN_HELP, SIMULATED_DOMAINS
    from zsrl_bench.training.replication import RESIMULATED_DOMAINS

    assert {name: d.spec for name, d in DOMAINS.items()} == DOMAIN_TABLE
    assert all(DOMAINS[name].spec is spec for name, spec in DOMAIN_TABLE.items())
    assert DOMAIN_HELP.split(" | ") == list(DOMAIN_TABLE)
    assert SIMULATED_DOMAINS == EXORL_DOMAINS == RESIMULATED_DOMAINS == DMC_DOMAINS
    assert "kitchen" not in DMC_DOMAINS and "cartpole" in DMC_DOMAINS
    script = ("import sys; from analysis.scores import max_return; "
              "import zsrl_bench.training.config; "
              "print(max_return('cartpole'), max_return('jaco'), max_return('kitchen'), "
              "[m for m in ('torch', 'mujoco', 'dm_control') if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1000.0", "250.0", "4.0", "[]"]
