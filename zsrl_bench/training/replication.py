"""Replication switches: the places where the code behind the paper's numbers evaluated a
task differently from its definition. All are off by default (the harness scores the tasks as
ExORL defines them and as its data were collected); a run turns them on to reproduce a paper
cell made by that code.

- ``replicate_jaco_top_right``: zero-shot-rl's and BREEZE's ``rewards/jaco/reach_top_right.py``
  build the reward from ``dmc.make("jaco_reach_bottom_right")``, so ``reach_top_right`` is scored,
  and its z inferred, with the bottom-right target (seohongpark/HILP scores the true target).
- ``replicate_unscaled_actions``: zero-shot-rl and BREEZE evaluate walker and quadruped on
  ``custom_dmc_tasks.make(...)`` without dm_control's ``action_scale`` wrapper, so a policy's
  actions in [-1, 1] reach the actuators as given (quadruped's ranges are not [-1, 1]), and their
  reward-inference samples are re-simulated through the same unscaled environment
  (``rewards/__init__.py``, ``process_timesteps``). Walker's ranges are [-1, 1], so the switch
  changes walker's numbers only by rounding.
- ``replicate_resimulated_rewards``: ExORL's ``relable_episode`` labels a stored state with the
  physics state restored and the control left as the fresh environment has it (zero), while
  zero-shot-rl's reward inference re-simulates the step with the stored action, so the control is
  that action. The two differ where a reward reads ``physics.control()`` (point_mass_maze's and
  cartpole's small-control terms); the default is ExORL's, the dataset's own definition. The
  switch re-simulates the reward-inference samples (actions scaled, unless
  ``replicate_unscaled_actions`` is also on).
- ``replicate_stale_reward_set``: that re-simulation as ``process_timesteps`` runs it on its
  fresh environment: samples in the order drawn, ``physics.set_state`` without ``mj_forward``
  (each step starts from the previous sample's derived quantities), and ``env.step``'s hidden
  resets (the first sample, and the one after each episode end, is an initial state instead of
  a step). The environment's RNG is the run seed's (``cdmc.make(task_kwargs={"random": seed})``)
  except on jaco, whose ``dmc.make`` uses its default seed 1 (``STALE_RESET_SEEDS``).

This module is the one list of which switch applies where; it imports no simulator (the
options and their checks load without MuJoCo).
"""

from __future__ import annotations

from collections.abc import Sequence

from zsrl_bench.core.domains import DMC_DOMAINS

# reach_top_right is rewarded by reach_bottom_right's target in the references named above
JACO_TOP_RIGHT_ALIAS = {"reach_top_right": "reach_bottom_right"}
# domains evaluated without the action-scale wrapper by zero-shot-rl and BREEZE
UNSCALED_DOMAINS = ("walker", "quadruped")
# domains whose steps can be re-simulated from stored physics (envs.batch.LEAN_DOMAINS)
RESIMULATED_DOMAINS = DMC_DOMAINS
SWITCH_DOMAINS = {"replicate_jaco_top_right": ("jaco",),
                  "replicate_unscaled_actions": UNSCALED_DOMAINS,
                  "replicate_resimulated_rewards": RESIMULATED_DOMAINS,
                  "replicate_stale_reward_set": RESIMULATED_DOMAINS}
# the seed of the reward environment's RNG where it is not the run's (zero-shot-rl's and BREEZE's
# rewards/__init__.py build jaco's with dmc.make(name=...), whose seed defaults to 1)
STALE_RESET_SEEDS = {"jaco": 1}


def stale_reset_seed(domain: str, run_seed: int) -> int:
    """The seed of the hidden resets' initial states under ``replicate_stale_reward_set``."""
    return STALE_RESET_SEEDS.get(domain, run_seed)


def check_switches(domain: str, jaco_top_right: bool, unscaled_actions: bool,
                   resimulated_rewards: bool = False, stale_reward_set: bool = False) -> None:
    """A switch turned on for a domain it does not apply to gets one line (no silent no-op)."""
    for name, on in (("replicate_jaco_top_right", jaco_top_right),
                     ("replicate_unscaled_actions", unscaled_actions),
                     ("replicate_resimulated_rewards", resimulated_rewards),
                     ("replicate_stale_reward_set", stale_reward_set)):
        if on and domain not in SWITCH_DOMAINS[name]:
            raise ValueError(f"{name}=true applies to domain "
                             f"{' or '.join(SWITCH_DOMAINS[name])}, not {domain}; set it only "
                             f"for those cells (a grid's domain_train: or cell_train:)")


def reward_tasks(domain: str, tasks: Sequence[str], jaco_top_right: bool) -> dict[str, str]:
    """{task: the task whose reward scores it}: the identity unless the top-right switch is on."""
    alias = JACO_TOP_RIGHT_ALIAS if jaco_top_right and domain == "jaco" else {}
    return {task: alias.get(task, task) for task in tasks}
