"""The offline trainer: one method, one dataset, one seed -> one run record.

Reward-free training for ``steps`` updates; every ``eval_every`` updates, zero-shot evaluation on
the domain's tasks (z from each task's fixed reward set) and M/Q diagnostics. Checkpoints are
written atomically; rerunning the same command resumes from the latest one and, on CPU with the
same seed, ends with exactly the numbers of an uninterrupted run.
"""

from __future__ import annotations

import math
import os
import sys
import time
import traceback
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from zsrl_bench.agents import registry
from zsrl_bench.agents.protocol import Agent, MethodConfig, restore_generator
from zsrl_bench.core import signals
from zsrl_bench.core.atomic import atomic_open, write_json
from zsrl_bench.core.config import ConfigError, build, check_counts, to_dict
from zsrl_bench.core.errors import RunFailed, UserError, first_line
from zsrl_bench.core.paths import data_root
from zsrl_bench.data.dataset import OfflineDataset, dataset_fingerprint
from zsrl_bench.data.relabel import row_rewards
from zsrl_bench.data.reward_set import custom_reward_set, reward_sets
from zsrl_bench.data.sources import dataset_location, load_dataset_raw
from zsrl_bench.envs import check_tasks, get_domain
from zsrl_bench.envs.batch import EnvBatch
from zsrl_bench.envs.custom_reward import CustomReward, load_reward
from zsrl_bench.records.lock import RunLock
from zsrl_bench.records.runs import (
    EVAL_COLUMNS,
    PROTOCOL_VERSION,
    RunRecord,
    check_run_folder,
    now,
    package_versions,
    source_state,
    with_legacy_values,
)
from zsrl_bench.training.compiled import compiled_update
from zsrl_bench.training.config import (
    EvalConfig,
    TrainConfig,
    check_device,
    check_threads,
    check_train_config,
    default_run_dir,
    regime,
)
from zsrl_bench.training.diagnostics import save_samples, value_samples
from zsrl_bench.training.evaluate import TaskResult, evaluate, make_eval_envs
from zsrl_bench.training.identity import config_difference, config_yaml, run_config
from zsrl_bench.training.replication import reward_tasks, stale_reset_seed
from zsrl_bench.training.tracking import Tracker, make_tracker


def check_sizes(cfg: TrainConfig, batch_size: int, transitions: int, reward_set: bool) -> None:
    """The batch and the reward-inference set must fit in the dataset's transitions."""
    if not 1 <= batch_size <= transitions:
        raise ConfigError(f"batch_size={batch_size} (agent.batch_size=) must be between 1 and the "
                          f"dataset's {transitions} transitions")
    if reward_set and cfg.reward_set_size > transitions:
        raise ConfigError(f"reward_set_size={cfg.reward_set_size} exceeds the dataset's "
                          f"{transitions} transitions; pass reward_set_size={transitions} or "
                          f"fewer, or use a larger dataset")


def algorithm_config(cfg: TrainConfig) -> MethodConfig:
    """The algorithm's config: defaults, then per-run defaults, the preset, ``agent.*`` overrides.

    Per-run defaults come from the config class's ``for_run(domain, dataset, regime)`` (e.g.
    BREEZE's per-domain tables, HILP's per-domain gamma), so every such choice is data that
    ``agent.<field>=`` can still override.
    """
    return registry.method_config(cfg.algorithm, cfg.domain, cfg.dataset, regime(cfg), cfg.preset,
                                  cfg.agent)


def method_defaults(cfg: TrainConfig) -> dict[str, Any]:
    """The run's method config before ``agent.*`` overrides (field defaults, per-run rows,
    preset), as a plain dict."""
    return to_dict(registry.method_config(cfg.algorithm, cfg.domain, cfg.dataset, regime(cfg),
                                          cfg.preset))


def expected_config_yaml(cfg: TrainConfig) -> str:
    """The config.yaml a run of ``cfg`` writes (train options and the resolved algorithm
    config: defaults, per-run rows, preset, overrides): a grid cell's full identity."""
    return config_yaml(run_config(cfg, to_dict(algorithm_config(cfg)), method_defaults(cfg)))


def run_tasks(cfg: TrainConfig) -> list[str]:
    """The tasks a run evaluates (and a single-task reference trains): ``tasks``, else its
    domain's for the dataset."""
    return list(cfg.tasks) or list(get_domain(cfg.domain).tasks_for(cfg.dataset))


class Trainer:
    """Holds a run's dataset, agent, RNG and record; ``run()`` trains to ``steps``."""

    def __init__(self, cfg: TrainConfig):
        check_train_config(cfg)
        self.cfg = cfg
        self.device = torch.device(cfg.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise UserError(f"device={cfg.device} but CUDA is not available; use device=cpu")
        if self.device.type == "cuda" and (self.device.index or 0) >= torch.cuda.device_count():
            raise UserError(f"device={cfg.device}: this machine has "
                            f"{torch.cuda.device_count()} GPU(s) (cuda:0 to cuda:"
                            f"{torch.cuda.device_count() - 1})")
        self.spec = registry.get(cfg.algorithm)
        self._eval_envs: EnvBatch | None = None
        self.domain = get_domain(cfg.domain)
        self.tasks = check_tasks(cfg.domain, run_tasks(cfg))
        self.algo_cfg = algorithm_config(cfg)
        self.record = RunRecord(cfg.run_dir or default_run_dir(cfg))
        self.dataset_path = dataset_location(cfg.source, cfg.domain, cfg.dataset,
                                             data_root(cfg.data_root))
        self.config = run_config(cfg, to_dict(self.algo_cfg), method_defaults(cfg))
        self.yaml = config_yaml(self.config)
        self._stop = signals.StopFlag()
        self.tracker: Tracker | None = None  # logger=tensorboard|wandb, while run() trains
        # the top-right replication switch (training/replication.py): which task's reward
        # scores each task
        self.reward_of = reward_tasks(cfg.domain, self.tasks, cfg.replicate_jaco_top_right)

    def _check_same_config(self) -> None:
        diff = config_difference(self.record.config_path, self.yaml)
        if diff:
            raise UserError(f"{self.record.path} holds a run with a different config "
                            f"({', '.join(diff)}); choose another run_dir= or "
                            f"delete that directory")

    def setup(self) -> None:
        cfg = self.cfg
        raw = load_dataset_raw(cfg.source, cfg.domain, cfg.dataset, data_root(cfg.data_root),
                               self.domain.spec, cfg.max_episodes)
        self.dataset = OfflineDataset(raw, self.device, cfg.subsample)
        by_goal = self.domain.spec.goal_conditioned or cfg.z_from_goal
        per_task = self.spec.agent_cls.per_task
        check_sizes(cfg, self.algo_cfg.batch_size, len(self.dataset), not (by_goal or per_task))
        if per_task:  # a single-task reference: one learner per task, on that task's rewards
            if self.domain.spec.goal_conditioned:
                raise UserError(f"{cfg.algorithm} trains on task rewards; domain {cfg.domain}'s "
                                f"tasks are goals without them: use a DMC domain")
            self.dataset.attach_rewards(row_rewards(
                raw.physics, raw.files, self.dataset_path, cfg.domain,
                [self.reward_of[task] for task in self.tasks]))
        if cfg.threads:  # what the run record's torch_threads then says
            torch.set_num_threads(cfg.threads)
        torch.set_float32_matmul_precision(cfg.matmul_precision)
        torch.manual_seed(cfg.seed)
        extra = {"tasks": list(self.tasks)} if per_task else {}
        self.agent: Agent = self.spec.agent_cls(self.algo_cfg, self.dataset.obs_dim,
                                                self.dataset.action_dim, self.device, cfg.seed,
                                                **extra)
        self.agent.prepare(self.dataset)  # what the method needs of the data (most: nothing)
        # compile_update: the same update as compiled graphs (built lazily, on the first call)
        self.update = (compiled_update(self.agent.update, self.device, cfg.compile_backend)
                       if cfg.compile_update else self.agent.update)
        self.generator = torch.Generator(device=self.device).manual_seed(cfg.seed)
        # Goal domains (and the maze with z_from_goal) infer z from each task's goal observation
        # (Kitchen's robot part: dataset row 0).
        # (a single-task reference needs neither: z names the task's learner, z_for_task)
        self.goals: dict[str, torch.Tensor] = {}
        self.reward_sets = {}
        self.infers_from_rewards = not per_task and not by_goal  # z from reward-labelled samples
        if by_goal and not per_task:
            reference = raw.observations[0]
            self.goals = {task: torch.as_tensor(self.domain.goal_observation(task, reference),
                                                device=self.device) for task in self.tasks}
        elif not per_task and not self.redraws_reward_set:
            self.reward_sets = self._draw_reward_sets(self.reward_set_draw)
        self._reward_sets_step: int | None = None  # the step self.reward_sets were drawn for
        self.batch_size = self.algo_cfg.batch_size

    def _save_checkpoint(self, step: int) -> None:
        state = {"step": step, "agent": self.agent.state_dict(),
                 "generator": self.generator.get_state()}
        with atomic_open(self.record.checkpoint_path, "wb") as handle:
            torch.save(state, handle)

    def _load_checkpoint(self) -> int:
        path = self.record.checkpoint_path
        if not path.is_file():
            return 0
        # on the CPU: load_state_dict copies weights and optimizer state to their parameters'
        # devices, while non-fused Adam's step counters stay on the CPU (on the device they
        # would cost a host sync per parameter in every update)
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
            self.agent.load_state_dict(state["agent"])
            step = int(state["step"])
        except Exception as err:  # truncated, empty, or another method's file
            detail = first_line(err)[:120]
            raise UserError(f"{path}: not a readable checkpoint of this run ({detail}); a run "
                            f"keeps only this one, so delete it and rerun the same command to "
                            f"train the run again from step 0") from None
        if not restore_generator(self.generator, state["generator"]):
            print(f"note: {path} was written on another device type than {self.device}; "
                  f"weights loaded, random generators start from the seed")
        return step

    def make_eval_envs(self, tasks: list[str], episodes: int, workers: int | None) -> EnvBatch:
        """The run's evaluation environments, with its replication switches."""
        return make_eval_envs(self.cfg.domain, tasks, episodes, workers=workers,
                              reward_of=self.reward_of,
                              scale_actions=not self.cfg.replicate_unscaled_actions)

    @property
    def reward_set_draw(self) -> int:
        """The seed of the reward-inference rows: ``reward_set_seed``, else the run's seed."""
        return self.cfg.seed if self.cfg.reward_set_seed is None else self.cfg.reward_set_seed

    @property
    def redraws_reward_set(self) -> bool:
        """Whether each evaluation draws its own reward-inference set (``reward_set_redraw``,
        null: the method's reference rule, ``REDRAW_REWARD_SET``)."""
        if self.cfg.reward_set_redraw is not None:
            return bool(self.cfg.reward_set_redraw)
        return bool(self.spec.config_cls.REDRAW_REWARD_SET)

    def _draw_reward_sets(self, seed: int) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        cfg = self.cfg
        return reward_sets(self.dataset, self.dataset_path, cfg.domain, self.tasks,
                           cfg.reward_set_size, seed, reward_of=self.reward_of,
                           resimulate=(cfg.replicate_unscaled_actions
                                       or cfg.replicate_resimulated_rewards),
                           scale_actions=not cfg.replicate_unscaled_actions,
                           stale=cfg.replicate_stale_reward_set,
                           reset_seed=stale_reset_seed(cfg.domain, cfg.seed))

    def reward_sets_at(self, step: int) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """{task: (next_obs [n, o], rewards [n])} that the evaluation at ``step`` infers z from:
        the run's one draw, or with ``redraws_reward_set`` a draw of its own, seeded by
        (``reward_set_draw``, step), so a re-evaluation of that step sees the same samples."""
        if not self.redraws_reward_set:
            return self.reward_sets
        if self._reward_sets_step != step:
            seed = int(np.random.SeedSequence([self.reward_set_draw, step]).generate_state(1)[0])
            self.reward_sets, self._reward_sets_step = self._draw_reward_sets(seed), step
        return self.reward_sets

    def infer_z_from_reward(self, reward: CustomReward) -> torch.Tensor:
        """z [d] of a user's reward function, labelled on the rows a task's reward set uses."""
        if self.spec.agent_cls.per_task:
            raise UserError(f"{self.cfg.algorithm} is a single-task reference: it acts for the "
                            f"tasks it trained on ({', '.join(self.agent.tasks)}), not for a new "
                            f"reward")
        if self.domain.spec.goal_conditioned:
            raise UserError(f"domain {self.cfg.domain}'s tasks are goals: a reward= function "
                            f"needs a domain whose z comes from rewards")
        next_obs, rewards = custom_reward_set(self.dataset, self.cfg.domain, reward,
                                              self.cfg.reward_set_size, self.reward_set_draw)
        return self.agent.infer_z_from_rewards(next_obs, rewards)

    def infer_z(self, step: int = 0) -> dict[str, torch.Tensor]:
        """{task: z [d]} for the evaluation at ``step``."""
        if self.spec.agent_cls.per_task:
            return {task: self.agent.z_for_task(task) for task in self.tasks}
        if self.goals:
            return {task: self.agent.infer_z_from_goal(goal) for task, goal in self.goals.items()}
        return {task: self.agent.infer_z_from_rewards(obs, rewards)
                for task, (obs, rewards) in self.reward_sets_at(step).items()}

    def evaluate(self, step: int) -> list[TaskResult]:
        z_by_task = self.infer_z(step)
        if self._eval_envs is None:  # built once per run, reseeded at every evaluation
            self._eval_envs = self.make_eval_envs(list(z_by_task), self.cfg.eval_episodes,
                                                  self.cfg.eval_workers)
        results = evaluate(self.agent, self.cfg.domain, z_by_task, self.cfg.eval_episodes,
                           self.cfg.seed, step, self.device, goal_by_task=self.goals or None,
                           envs=self._eval_envs, should_stop=self._stop.check)
        rows = [{"step": step, "task": r.task, "episode": e, "return": value}
                for r in results for e, value in enumerate(r.returns)]
        self.record.append_rows(self.record.eval_path, rows)
        if self.tracker is not None:
            self.tracker.evaluation(step, {r.task: (r.iqm, r.mean) for r in results})
        save_samples(self.record.diagnostics_dir, step,
                     value_samples(self.agent, self.dataset, z_by_task, self.cfg.seed, step))
        return results

    def run(self) -> dict[str, Any]:
        """Train (or resume) to ``steps`` holding the run's lock; returns meta.json's content."""
        check_threads(self.cfg)  # where it trains: a Slurm node's cores, not the login node's
        check_run_folder(self.record.path)
        with RunLock(self.record.path):
            return self._run()

    def _run(self) -> dict[str, Any]:
        cfg, record = self.cfg, self.record
        self._check_same_config()
        if record.read_meta().get("status") == "finished" and record.final_path.is_file():
            print(f"{record.path}: already finished", file=sys.stderr)
            return record.read_meta()
        self._step = 0
        try:
            self.setup()
            start = self._load_checkpoint()
        except UserError:  # bad input (data, options, a corrupt checkpoint): its own one line
            raise
        except Exception as err:  # e.g. agent.z_dim too large to allocate
            raise self._failed(err) from err
        record.truncate_after(start)
        record.write_config(self.yaml)
        meta = record.update_meta(status="running", step=start, algorithm=cfg.algorithm,
                                  domain=cfg.domain, dataset=cfg.dataset, source=cfg.source,
                                  regime=regime(cfg), seed=cfg.seed, protocol=PROTOCOL_VERSION,
                                  **source_state(),
                                  packages=package_versions(), device=str(self.device),
                                  torch_threads=torch.get_num_threads(),
                                  matmul_precision=torch.get_float32_matmul_precision(),
                                  dataset_id=dataset_fingerprint(self.dataset.raw),
                                  dataset_path=str(self.dataset_path),
                                  dataset_size=self.dataset.describe(), preset=cfg.preset,
                                  variant=cfg.variant, error=None,
                                  reward_set_redraw=(self.redraws_reward_set
                                                     and self.infers_from_rewards),
                                  started=record.read_meta().get("started", now()),
                                  resumed_at=start or None)
        if cfg.preset:
            overrides = self.spec.config_cls.PRESETS[cfg.preset]
            print(f"preset={cfg.preset}: {cfg.algorithm} with {overrides} (not the paper's "
                  "settings)", file=sys.stderr)
        self._step = start
        self.tracker = make_tracker(
            cfg.logger, record, f"{cfg.algorithm}-{cfg.domain}-{cfg.dataset}-seed{cfg.seed}",
            start, self.yaml, self.config,
            {k: meta.get(k) for k in ("git_commit", "git_diff_sha256", "packages", "device",
                                      "dataset_id", "dataset_path", "protocol")},
            cfg.wandb_project, cfg.wandb_mode)
        try:
            step = self._train_loop(start)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: resumable from the last checkpoint
            record.update_meta(status="interrupted", ended=now())
            raise
        except Exception as err:
            raise self._failed(err) from err
        finally:
            if self.tracker is not None:
                self.tracker.close()
                self.tracker = None
        write_json(record.final_path, summarize(record, self.domain.spec.score_scale))
        return record.update_meta(status="finished", step=step, ended=now())

    def _failed(self, err: Exception) -> RunFailed:
        """Record a failure (status failed, the error in one line, the traceback in
        error.txt) and the one-line error to raise."""
        record = self.record
        error = f"{type(err).__name__}: {first_line(err)}"
        record.update_meta(status="failed", step=self._step, error=error, ended=now())
        (record.path / "error.txt").write_text(traceback.format_exc())
        return RunFailed(f"run failed at step {self._step}: {error} (record: {record.path})")

    def _train_loop(self, start: int) -> int:
        cfg = self.cfg
        checkpoint_every = cfg.checkpoint_every or cfg.eval_every
        bar = tqdm(total=cfg.steps, initial=start, unit="upd", disable=not cfg.progress,
                   file=sys.stderr, mininterval=1.0, dynamic_ncols=True)
        self._step = start
        with signals.handling(self._stop):  # a stop signal ends the loop between two updates
            return self._loop(start, bar, checkpoint_every)

    def _write_train_rows(self, rows: list[dict[str, Any]]) -> None:
        """train.csv gets the rows (the canonical record), then the tracker, if any."""
        self.record.append_rows(self.record.train_path, rows)
        if self.tracker is not None and rows:
            self.tracker.train_rows(rows)

    def _loop(self, start: int, bar: Any, checkpoint_every: int) -> int:
        cfg = self.cfg
        pending: list[dict[str, Any]] = []
        # updates/s covers update steps only: the clock restarts after evaluations/checkpoints
        tick, since = time.perf_counter(), start
        for step in range(start + 1, cfg.steps + 1):
            self._stop.check()
            self._step = step
            metrics = self.update(self.dataset.sample(self.batch_size, self.generator))
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                row = {"step": step, **{k: float(v) for k, v in metrics.items()}}
                bad = [k for k, v in row.items() if not math.isfinite(v)]
                if bad:
                    raise FloatingPointError(f"non-finite {', '.join(bad)} at step {step}")
                elapsed = time.perf_counter() - tick
                row["updates_per_s"] = (step - since) / elapsed if elapsed > 0 else float("nan")
                tick, since = time.perf_counter(), step
                pending.append(row)
                self.record.write_progress(step, cfg.steps, row["updates_per_s"])
            if step % cfg.eval_every == 0 or step == cfg.steps:
                self._write_train_rows(pending)
                pending = []
                results = self.evaluate(step)
                bar.set_postfix_str(" ".join(f"{r.task}={r.iqm:.0f}" for r in results))
            if step % checkpoint_every == 0 or step == cfg.steps:
                self._write_train_rows(pending)
                pending = []
                self._save_checkpoint(step)
                self.record.update_meta(step=step)
            if step % cfg.eval_every == 0 or step % checkpoint_every == 0:
                tick, since = time.perf_counter(), step
        bar.close()
        return cfg.steps


def summarize(record: RunRecord, score_scale: float = 1.0) -> dict[str, Any]:
    """final.json: per-task IQM/mean at the last and at the best evaluation step.

    "best" is the step with the highest domain score (mean over tasks of the per-task IQM), the
    paper's protocol for one seed; selecting by online rollouts is optimistic, so "last" is
    reported beside it. A domain with a ``score_scale`` other than 1 (Kitchen: 25) also gets
    ``normalized_score`` = score_scale x domain_score.
    """
    rows = record.read_rows(record.eval_path)
    by_step: dict[int, dict[str, list[float]]] = {}
    for row in rows:
        by_step.setdefault(int(row["step"]), {}).setdefault(row["task"], []).append(
            float(row["return"]))

    def entry(step: int) -> dict[str, Any]:
        tasks = {t: {"iqm": TaskResult(t, v).iqm, "mean": TaskResult(t, v).mean,
                     "episodes": len(v)} for t, v in by_step[step].items()}
        score = sum(t["iqm"] for t in tasks.values()) / len(tasks)
        out = {"step": step, "domain_score": score, "tasks": tasks}
        if score_scale != 1.0:
            out["normalized_score"] = score_scale * score
        return out

    if not by_step:
        return {"last": None, "best": None}
    steps = sorted(by_step)
    entries = {s: entry(s) for s in steps}
    best = max(steps, key=lambda s: (entries[s]["domain_score"], -s))
    return {"last": entries[steps[-1]], "best": entries[best],
            "note": "best = evaluation step with the highest domain score (optimistic); "
                    "last = final evaluation", "eval_columns": list(EVAL_COLUMNS)}


def print_table(summary: dict[str, Any], title: str) -> None:
    """A per-task table of a run's last and best evaluation."""
    last, best = summary["last"], summary["best"]
    if last is None:
        print(f"{title}: no evaluation")
        return
    print(title)
    print(f"  {'task':<20s} {'last IQM':>10s} {'last mean':>10s} {'best IQM':>10s}")
    for task, values in last["tasks"].items():
        print(f"  {task:<20s} {values['iqm']:10.1f} {values['mean']:10.1f} "
              f"{best['tasks'][task]['iqm']:10.1f}")
    print(f"  {'domain score':<20s} {last['domain_score']:10.1f} {'':>10s} "
          f"{best['domain_score']:10.1f}")
    print(f"  (last = step {last['step']}; best = step {best['step']}, selected by rollouts)")


def run_train(cfg: TrainConfig) -> None:
    trainer = Trainer(cfg)
    meta = trainer.run()
    summary = summarize(trainer.record)
    print_table(summary, f"{cfg.algorithm} on {cfg.domain}/{cfg.dataset} ({regime(cfg)}), "
                         f"seed {cfg.seed}, {meta.get('step')} updates -> {trainer.record.path}")


def saved_train_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The training options a run directory with a checkpoint was trained with (its
    config.yaml), pointed at that directory; no checkpoint is a one-line error."""
    record = RunRecord(run_dir)
    if not str(run_dir) or not record.checkpoint_path.is_file():
        raise UserError(f"no checkpoint at {record.checkpoint_path}; pass run_dir= of a run "
                        f"trained with `zsrl train`")
    saved = OmegaConf.to_container(OmegaConf.load(record.config_path)["train"])
    train_cfg = build(TrainConfig, with_legacy_values(saved), context=str(record.config_path))
    train_cfg.run_dir = str(record.path)
    return train_cfg


def _check_trained_tasks(cfg: EvalConfig, algorithm: str, trained: list[str]) -> None:
    """A single-task reference acts only for the tasks it trained; a user's reward needs z."""
    if cfg.reward:
        raise UserError(f"reward={cfg.reward}: {algorithm} is a single-task reference; it acts "
                        f"for the tasks it trained ({', '.join(trained)}) and infers no z from a "
                        f"reward; evaluate a zero-shot method's run instead")
    unknown = [task for task in cfg.tasks or [] if task not in trained]
    if unknown:
        raise UserError(f"tasks={unknown}: {algorithm} at {cfg.run_dir} trained a learner for "
                        f"{', '.join(trained)} only; pass a subset of those (tasks=[...])")


def run_eval(cfg: EvalConfig) -> None:
    """Re-evaluate a run's latest checkpoint; writes <run_dir>/reeval/step_<N>.csv."""
    check_counts(cfg, ("eval_episodes", "eval_workers"))
    check_threads(cfg, ("eval_workers",))
    check_device(cfg.device)
    record = RunRecord(cfg.run_dir)
    train_cfg = saved_train_config(cfg.run_dir)
    for key in ("eval_episodes", "device", "data_root"):
        if getattr(cfg, key) is not None:
            setattr(train_cfg, key, getattr(cfg, key))
    trained = run_tasks(train_cfg)
    per_task = registry.get(train_cfg.algorithm).agent_cls.per_task
    if per_task:  # its checkpoint holds one learner per trained task: build with all of them
        _check_trained_tasks(cfg, train_cfg.algorithm, trained)
    elif cfg.tasks:
        train_cfg.tasks = cfg.tasks
    reward = load_reward(cfg.reward) if cfg.reward else None
    if reward is not None:
        train_cfg.tasks = [train_cfg.tasks[0] if train_cfg.tasks else
                           get_domain(train_cfg.domain).spec.tasks[0]]
    trainer = Trainer(train_cfg)
    trainer.setup()
    step = trainer._load_checkpoint()
    # outputs keyed by what distinguishes them: the reward's file, a task set of its own
    folder = record.path / "reeval"
    video_dir = record.path / "videos"
    if reward is None:
        z_by_task = trainer.infer_z(step)
        if per_task and cfg.tasks:
            z_by_task = {task: z_by_task[task] for task in cfg.tasks}
        label = None
        if list(z_by_task) != trained:
            key = "tasks-" + "+".join(z_by_task)
            folder, video_dir = folder / key, video_dir / key
    else:
        z_by_task = {trainer.tasks[0]: trainer.infer_z_from_reward(reward)}
        label = reward.label
        folder, video_dir = folder / f"reward_{reward.key}", video_dir / f"reward_{reward.key}"
    out = folder / f"step_{step}.csv"
    envs = trainer.make_eval_envs(list(z_by_task), train_cfg.eval_episodes, cfg.eval_workers)
    # a task of the run keeps its episode seeds (its index in the run's tasks), as in eval.csv
    index = {task: trained.index(task) for task in z_by_task if task in trained}
    results = evaluate(trainer.agent, train_cfg.domain, z_by_task, train_cfg.eval_episodes,
                       train_cfg.seed, step, trainer.device,
                       goal_by_task=None if reward else trainer.goals or None, envs=envs,
                       reward=reward, task_index=index if reward is None else None)
    if label is not None:  # the user's reward, in the environment of the task it ran in
        results = [TaskResult(label, r.returns) for r in results]
    rows = [{"step": step, "task": r.task, "episode": e, "return": v}
            for r in results for e, v in enumerate(r.returns)]
    record.write_rows(out, rows, list(EVAL_COLUMNS))
    where = f" with reward={cfg.reward} (environment of {trainer.tasks[0]})" if reward else ""
    print(f"re-evaluated {record.path} at step {step}{where} -> {out}")
    if cfg.video:
        from zsrl_bench.training.video import NoOffscreenGL, record_videos  # Pillow, GL

        try:
            videos = record_videos(trainer.agent, train_cfg.domain, z_by_task, train_cfg.seed,
                                   step, trainer.device, video_dir / f"step_{step}",
                                   goal_by_task=None if reward else trainer.goals or None,
                                   reward_of=trainer.reward_of,
                                   scale_actions=not train_cfg.replicate_unscaled_actions)
            print(f"videos: {', '.join(str(p) for p in videos.values())}")
        except NoOffscreenGL as err:  # the evaluation above is written: say so, exit 0
            print(f"zsrl eval: {err}", file=sys.stderr)
    for r in results:
        print(f"  {r.task:<20s} IQM {r.iqm:8.1f}  mean {r.mean:8.1f}  ({len(r.returns)} episodes)")
