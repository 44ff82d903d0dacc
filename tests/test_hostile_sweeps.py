"""Hostile sweeps and grids (issue 38): cells that would share a run folder, options that a
single ``zsrl train`` refuses, a 10,000-cell dry run and its Ctrl-C. Each refusal exits 2 with
at most two stderr lines naming the value and what to do, before anything is written."""

from __future__ import annotations

import hashlib
import json
import signal
import time
from pathlib import Path

import pytest

from zsrl_bench.cli import main
from zsrl_bench.core import signals

# the issue's $TR: a tiny uniform run on a local walker dataset (no dataset needed to refuse)
TR = ["algorithm=uniform", "domain=walker", "dataset=random", "source=local", "steps=20",
      "eval_every=10", "eval_episodes=1", "log_every=10", "preset=tiny", "reward_set_size=2000"]


def _files(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def refused(capsys, args: list[str], root: Path, expect: str) -> str:
    """Run ``zsrl args``: exit code 2, one or two stderr lines holding ``expect``, and no file
    under ``root`` written, changed or removed. Returns stderr."""
    before = _files(root)
    capsys.readouterr()
    assert main(args) == 2, args
    err = capsys.readouterr().err.strip()
    assert 1 <= len(err.splitlines()) <= 2, err
    assert expect in err and "Traceback" not in err, err
    assert _files(root) == before
    return err


def _grid(tmp_path: Path, body: str, seeds: str = "[0]") -> Path:
    path = tmp_path / "g.yaml"
    path.write_text(f"name: g\nmethods: [uniform]\ndomains: [walker]\ndatasets: [random]\n"
                    f"seeds: {seeds}\nsource: local\n{body}")
    return path


# ---- case 3: two cells never share a run folder ---------------------------------------------

@pytest.mark.parametrize(("seeds", "body", "advice"), [
    ("[0, 1]", "train: {{steps: 20, run_dir: {run}}}\n", "drop run_dir"),
    ("[0]", "variants:\n  a: {{variant: same}}\n  b: {{variant: same, steps: 5}}\n",
     "distinct variant: names"),
    ("[0]", "variants:\n  a: {{variant: null}}\n  b: {{variant: null, steps: 5}}\n",
     "distinct variant: names"),
    ("[0, 0]", "", "list seed 0 once"),
])
def test_cells_sharing_a_run_folder_are_refused_in_dry_runs(capsys, tmp_path: Path, seeds: str,
                                                           body: str, advice: str) -> None:
    run = tmp_path / "results" / "one"
    grid = _grid(tmp_path, body.format(run=run), seeds)
    err = refused(capsys, ["grid", f"grid={grid}", "dry_run=true",
                           f"results_root={tmp_path / 'results'}"], tmp_path,
                  "share the run folder")
    assert advice in err and len(err.splitlines()) == 1
    assert not (tmp_path / "results").exists()


def test_a_grid_launch_leaves_a_finished_record_in_a_shared_folder_alone(capsys,
                                                                         tmp_path: Path) -> None:
    run = tmp_path / "one"
    run.mkdir()
    (run / "meta.json").write_text(json.dumps({"status": "finished", "step": 20}))
    grid = _grid(tmp_path, f"train: {{steps: 20, run_dir: {run}}}\n", "[0, 1]")
    err = refused(capsys, ["grid", f"grid={grid}", "workers=1", "progress_every=0"], tmp_path,
                  f"share the run folder {run}")
    assert "'uniform walker/random seed 0' and 'uniform walker/random seed 1'" in err
    assert json.loads((run / "meta.json").read_text())["status"] == "finished"


def test_a_sweep_refuses_a_shared_folder_as_a_grid_does(capsys, tmp_path: Path) -> None:
    refused(capsys, ["train", "-m", "seed=0,1", *TR, f"run_dir={tmp_path / 'one'}",
                     "dry_run=true"], tmp_path, "would share the run directory")


# ---- case 7: a sweep and a grid check every cell as `zsrl train` does ------------------------

CHECKS = [  # (sweep options, the same as one run's options, what both say)
    (["steps=0"], ["steps=0"], "steps=0: must be an integer >= 1"),
    (["seed=-1,0"], ["seed=-1"], "seed=-1: must be an integer >= 0"),
    (["domain=walkr"], ["domain=walkr"], "unknown domain 'walkr'"),
    (["device=gpu"], ["device=gpu"], "device=gpu: use cpu, cuda or cuda:N"),
    (["matmul_precision=bogus"], ["matmul_precision=bogus"],
     "matmul_precision=bogus: use highest, high or medium"),
    (["replicate_unscaled_actions=true", "domain=cartpole"],
     ["replicate_unscaled_actions=true", "domain=cartpole"],
     "replicate_unscaled_actions=true applies to domain walker or quadruped"),
    (["tasks=[balanse]"], ["tasks=[balanse]"], "unknown task 'balanse' for domain walker"),
]


@pytest.mark.parametrize("dry_run", [True, False], ids=["dry_run", "launch"])
@pytest.mark.parametrize(("sweep", "single", "expect"), CHECKS,
                         ids=[c[0][0].split("=")[0] for c in CHECKS])
def test_a_sweep_refuses_what_zsrl_train_refuses(capsys, tmp_path: Path, sweep: list[str],
                                                 single: list[str], expect: str,
                                                 dry_run: bool) -> None:
    roots = [f"results_root={tmp_path / 'results'}", f"data_root={tmp_path / 'data'}"]
    extra = ["dry_run=true"] if dry_run else ["workers=1", "progress_every=0"]
    args = ["train", "-m", *TR, "seed=0", *sweep, *roots, *extra]
    err = refused(capsys, args, tmp_path, expect)
    assert len(err.splitlines()) == 1 and not (tmp_path / "results").exists()
    if dry_run:  # the same words as one run's refusal: the same check
        one = refused(capsys, ["train", *TR, *single, *roots], tmp_path, expect)
        assert one.split(": error: ", 1)[1] in err


@pytest.mark.parametrize(("seeds", "body", "expect"), [
    ("[-1]", "", "seed=-1: must be an integer >= 0"),
    ("[0]", "train: {tasks: [balanse]}\n", "unknown task 'balanse' for domain walker"),
    ("[0]", "train: {device: gpu}\n", "device=gpu: use cpu, cuda or cuda:N"),
    ("[0]", "train: {steps: 0}\n", "steps=0: must be an integer >= 1"),
])
@pytest.mark.parametrize("dry_run", [True, False], ids=["dry_run", "launch"])
def test_a_grid_refuses_what_zsrl_train_refuses(capsys, tmp_path: Path, seeds: str, body: str,
                                                expect: str, dry_run: bool) -> None:
    grid = _grid(tmp_path, body, seeds)
    extra = ["dry_run=true"] if dry_run else ["workers=1", "progress_every=0"]
    refused(capsys, ["grid", f"grid={grid}", f"results_root={tmp_path / 'results'}", *extra],
            tmp_path, expect)
    assert not (tmp_path / "results").exists()


def test_a_grid_method_typo_is_refused_naming_the_methods(capsys, tmp_path: Path) -> None:
    grid = _grid(tmp_path, "").read_text().replace("[uniform]", "[uniform, unifrom]")
    (tmp_path / "g.yaml").write_text(grid)
    err = refused(capsys, ["grid", f"grid={tmp_path / 'g.yaml'}", "dry_run=true"], tmp_path,
                  "unknown method 'unifrom'")
    assert "known: " in err and "uniform" in err.split("known: ")[1]
    assert "not registered yet" not in err


def test_a_declared_but_unregistered_method_is_skipped_with_a_note(capsys, tmp_path: Path,
                                                                  monkeypatch) -> None:
    """A name a plug-in's source declares that the registry did not register (e.g. a register
    call behind a condition) keeps the old note: its cells are skipped."""
    import zsrl_bench.launch.launcher as launcher

    declared = launcher.declared_names()
    monkeypatch.setattr(launcher, "declared_names", lambda: {**declared, "later": "algorithms.x"})
    grid = _grid(tmp_path, "").read_text().replace("[uniform]", "[uniform, later]")
    (tmp_path / "g.yaml").write_text(grid)
    capsys.readouterr()
    assert main(["grid", f"grid={tmp_path / 'g.yaml'}", "dry_run=true"]) == 0
    assert "not registered yet (their cells would be skipped): later" in capsys.readouterr().err


def test_a_sweep_refuses_a_run_dir_that_is_no_run_record(capsys, tmp_path: Path) -> None:
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "cat.jpg").write_text("meow")
    refused(capsys, ["train", "-m", *TR, "seed=0", f"run_dir={folder}",
                     "dry_run=true"], tmp_path, "not a zsrl-bench run record (cat.jpg)")


# ---- case 10: large dry runs -------------------------------------------------------------------

def test_a_sweep_composes_once_per_method_layer(monkeypatch) -> None:
    """Jobs that differ only in plain fields share one Hydra composition, and each config is the
    one its own composition gives."""
    import zsrl_bench.cli.sweep as sweep_module
    from zsrl_bench.cli.compose import compose
    from zsrl_bench.cli.schemas import SCHEMAS

    calls = []
    monkeypatch.setattr(sweep_module, "compose", lambda *a, **k: calls.append(a) or compose(*a))
    args = ["algorithm=uniform,fb", "seed=range(0,2)", "tasks=[stand],[walk,run]",
            "checkpoint_every=null,5", "device=cuda:1", "preset=tiny", "agent.z_dim=4"]
    sweep, commands = sweep_module.sweep_commands(args)
    assert len(commands) == 2 * 2 * 2 * 2 and len(calls) == 2
    assert commands == [compose(SCHEMAS["train"], job).config for job in sweep.jobs]
    assert len({id(c.tasks) for c in commands}) == len(commands)  # no job shares a list


def _each_alone(args: list[str]) -> object:
    """Every job of ``args`` composed on its own: the configs, or the first error's words."""
    from zsrl_bench.cli.compose import compose, expand_sweep
    from zsrl_bench.cli.schemas import SCHEMAS
    from zsrl_bench.core.config import ConfigError

    try:
        return [compose(SCHEMAS["train"], job).config
                for job in expand_sweep(SCHEMAS["train"], args).jobs]
    except ConfigError as err:
        return str(err)


@pytest.mark.parametrize("args", [["seed=0,x"], ["eval_every=10,1.5"], ["seed=0,1", "++seed=5"],
                                  ["seed=0,1", "agent.z_dim='${seed}'"],
                                  ["seed=0,1", "steps='7',8", "reward_set_seed=null,'3'"]])
def test_values_a_shared_composition_cannot_take_compose_alone(args: list[str]) -> None:
    """A value that does not type, a key set twice, an interpolation: the same configs, or the
    same error, as composing each job alone."""
    from zsrl_bench.cli.sweep import sweep_commands
    from zsrl_bench.core.config import ConfigError

    args = ["algorithm=fb", "preset=tiny", *args]
    try:
        got: object = sweep_commands(args)[1]
    except ConfigError as err:
        got = str(err)
    assert got == _each_alone(args)


def test_a_thousand_cell_dry_run_takes_seconds(capsys, tmp_path: Path) -> None:
    start = time.perf_counter()
    assert main(["train", "-m", "seed=range(0,1000)", *TR, "dry_run=true",
                 f"results_root={tmp_path}"]) == 0
    elapsed = time.perf_counter() - start
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1000 and lines[999].endswith("seed=999 steps=20 eval_every=10 "
                                                      "eval_episodes=1 log_every=10 "
                                                      "reward_set_size=2000 preset=tiny "
                                                      f"results_root={tmp_path}")
    assert elapsed < 10, elapsed  # one composition per cell took 0.11 s: 110 s
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("command", ["sweep", "grid"])
def test_a_stopped_dry_run_does_not_advise_resuming(capsys, tmp_path: Path, monkeypatch,
                                                    command: str) -> None:
    from zsrl_bench.launch.grid import Cell

    def stop(self: Cell) -> str:
        raise signals.Interrupted(signal.SIGINT)

    monkeypatch.setattr(Cell, "command", stop)  # Ctrl-C while the cells print
    args = (["train", "-m", "seed=0,1", *TR] if command == "sweep" else
            ["grid", f"grid={_grid(tmp_path, '')}"])
    capsys.readouterr()
    assert main([*args, "dry_run=true", f"results_root={tmp_path / 'r'}"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted (SIGINT)" in err[0], err
    assert "nothing to resume" in err[0] and "to resume (" not in err[0]
    assert not (tmp_path / "r").exists()


# ---- case 6 and 11: the grid's protocol and name ----------------------------------------------

def test_a_grid_without_a_protocol_says_which_it_runs_under(capsys, tmp_path: Path) -> None:
    grid = _grid(tmp_path, "")
    assert main(["grid", f"grid={grid}", "dry_run=true", f"results_root={tmp_path / 'r'}"]) == 0
    err = capsys.readouterr().err
    assert "grid g states no protocol: its cells ran under evaluation protocol 2" in err
    stated = _grid(tmp_path, "protocol: 2\n")
    assert main(["grid", f"grid={stated}", "dry_run=true", f"results_root={tmp_path / 'r'}"]) == 0
    assert "states no protocol" not in capsys.readouterr().err


def test_save_grid_writes_the_protocol(tmp_path: Path) -> None:
    from zsrl_bench.cli.sweep import grid_text, sweep_cells, sweep_commands, sweep_grid

    sweep, commands = sweep_commands([*TR, "seed=0,1", f"results_root={tmp_path}"])
    text = grid_text(sweep_grid("saved", sweep_cells(sweep, commands), commands[0].slurm))
    assert "protocol: 2" in text and "protocol: null" not in text


def test_a_grid_name_that_leaves_the_reports_folder_is_refused(capsys, tmp_path: Path) -> None:
    grid = tmp_path / "up.yaml"
    grid.write_text("name: ../../outside\nmethods: [uniform]\ndomains: [walker]\n"
                    "datasets: [random]\nseeds: [0]\nsource: local\n")
    refused(capsys, ["report", f"grid={grid}", f"results_root={tmp_path / 'r'}"], tmp_path,
            "name '../../outside' names the report folder")


def test_threads_are_checked_where_cells_run_not_where_they_are_read(capsys,
                                                                     tmp_path: Path) -> None:
    """A grid's threads are its nodes': status and report read it on any machine; a local
    launch on this machine refuses more threads than it has."""
    from zsrl_bench.training.config import available_cores

    grid = _grid(tmp_path, f"protocol: 2\ntrain: {{threads: {available_cores() + 1}}}\n")
    assert main(["status", f"grid={grid}", f"results_root={tmp_path / 'r'}"]) == 0
    refused(capsys, ["grid", f"grid={grid}", f"results_root={tmp_path / 'r'}"], tmp_path,
            f"threads={available_cores() + 1}: this machine gives this process")


def test_save_grid_refuses_a_file_name_no_grid_can_have(capsys, tmp_path: Path) -> None:
    refused(capsys, ["train", "-m", *TR, "seed=0,1", f"save_grid={tmp_path / '_bad.yaml'}",
                     f"results_root={tmp_path / 'r'}"], tmp_path, "name '_bad' names the report")


def test_two_spellings_of_one_run_dir_are_one_folder(capsys, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    refused(capsys, ["train", "-m", *TR, f"run_dir=x,{tmp_path / 'x'}", "dry_run=true"],
            tmp_path, "would share the run directory")
