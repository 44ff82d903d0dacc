"""Grids: dry-run counts, skip/resume, the per-run lock, status, and the submitit path."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from zsrl_bench import cli
from zsrl_bench.agents import registry
from zsrl_bench.core.config import ConfigError
from zsrl_bench.core.errors import RunFailed, UserError
from zsrl_bench.data.collect import collect
from zsrl_bench.launch.cell import EXIT_LOCKED, CellJob, config_from_json
from zsrl_bench.launch.cell_state import cell_state
from zsrl_bench.launch.grid import cells, load_grid
from zsrl_bench.launch.launcher import default_workers
from zsrl_bench.launch.local_workers import launch_local
from zsrl_bench.launch.slurm_launch import launch_slurm
from zsrl_bench.records.lock import RunLock, RunLocked, is_locked
from zsrl_bench.records.runs import RunRecord

GRID = """
name: tiny
methods: [fb, not_a_method]
domains: [walker]
datasets: [random]
seeds: [0, 1]
source: local
train:
  steps: 10
  eval_every: 10
  eval_episodes: 1
  log_every: 5
  preset: tiny
  tasks: [stand]
  reward_set_size: 200
"""


@pytest.fixture(scope="module")
def data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    collect("walker", "random", 2, root, seed=0)
    return root


@pytest.fixture
def grid_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(GRID)
    return path


def fb_cells(grid_file: Path, results: Path, data_root: Path):
    spec = load_grid(str(grid_file))
    return [c for c in cells(spec, str(results), str(data_root)) if c.method == "fb"]


@pytest.mark.parametrize("grid,count", [("paper_full", 360), ("paper_100k", 240),
                                        ("zero_shot_rl_full", 300), ("zero_shot_rl_100k", 300)])
def test_dry_run_prints_one_command_per_cell(grid: str, count: int,
                                             capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["grid", f"grid={grid}", "dry_run=true"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == count
    assert all(line.startswith("zsrl train algorithm=") for line in lines)
    assert len(set(lines)) == count
    if grid.endswith("100k"):
        assert all("subsample=100000" in line for line in lines)
    if grid.startswith("zero_shot_rl"):  # the maze's z from its goal state, as zero-shot-rl
        maze_zero_shot = [("point_mass_maze" in line and "algorithm=cql" not in line)
                          for line in lines]
        assert [("z_from_goal=true" in line) for line in lines] == maze_zero_shot


@pytest.mark.parametrize("key,value", [("subsample", "100000"), ("source", "exorl"),
                                       ("seed", "3")])
def test_train_may_not_set_what_the_grid_owns(key: str, value: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "owned.yaml"
    path.write_text(GRID.replace("  steps: 10", f"  steps: 10\n  {key}: {value}"))
    assert cli.main(["grid", f"grid={path}", "dry_run=true"]) == 2
    err = capsys.readouterr().err
    assert f"train option(s) ['{key}'] are the grid's own fields" in err and "\n" == err[-1:]


def test_shipped_grids_load_from_any_working_directory(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # outside the checkout: the grid files ship in the package
    assert load_grid("demo").name == "demo"
    with pytest.raises(UserError, match="unknown grid 'nope'.*known: .*demo"):
        load_grid("nope")


def test_cell_command_reproduces_config(grid_file: Path, tmp_path: Path, data_root: Path) -> None:
    cell = fb_cells(grid_file, tmp_path, data_root)[1]
    argv = cell.argv()
    assert "seed=1" in argv and "preset=tiny" in argv and "tasks=[stand]" in argv
    from zsrl_bench.cli.compose import compose
    from zsrl_bench.cli.schemas import SCHEMAS, train_config

    assert train_config(compose(SCHEMAS["train"], argv).config) == cell.config


def fake_record(cell, status: str, error: str | None = None) -> None:
    record = RunRecord(cell.run_dir)
    record.update_meta(status=status, step=10 if status == "finished" else 5, error=error)
    if status == "finished":
        record.final_path.write_text(json.dumps({"last": None, "best": None}))


def test_rerun_skips_finished_and_resumes_failed(grid_file: Path, tmp_path: Path,
                                                 data_root: Path) -> None:
    results = tmp_path / "results"
    seed0, seed1 = fb_cells(grid_file, results, data_root)
    fake_record(seed0, "finished")
    fake_record(seed1, "failed", "RuntimeError: boom")
    assert cell_state(seed1).state == "failed"
    assert cell_state(seed1).error == "RuntimeError: boom"
    counts = launch_local([seed0, seed1], workers=1, say=lambda _: None)
    assert counts == {"finished": 1, "failed": 0, "skipped_finished": 1, "skipped_running": 0,
                      "skipped_stale": 0}
    assert RunRecord(seed1.run_dir).read_meta()["status"] == "finished"
    assert json.loads(seed0.run_dir.joinpath("final.json").read_text())["last"] is None  # untouched
    again = launch_local([seed0, seed1], workers=1, say=lambda _: None)
    assert again["skipped_finished"] == 2 and again["finished"] == 0


def test_lock_blocks_a_second_trainer(grid_file: Path, tmp_path: Path, data_root: Path) -> None:
    cell = fb_cells(grid_file, tmp_path, data_root)[0]
    with RunLock(cell.run_dir):
        assert is_locked(cell.run_dir)
        assert cell_state(cell).state == "running"
        with pytest.raises(RunLocked):
            RunLock(cell.run_dir).acquire()
        assert cli.main(["train", *cell.argv(), "progress=false"]) == EXIT_LOCKED
        counts = launch_local([cell], workers=1, say=lambda _: None)
        assert counts["skipped_running"] == 1 and counts["finished"] == 0
    assert not is_locked(cell.run_dir)


def test_two_concurrent_launches_train_each_cell_once(grid_file: Path, tmp_path: Path,
                                                      data_root: Path) -> None:
    grid_cells = fb_cells(grid_file, tmp_path, data_root)
    results: list[dict[str, int]] = []
    threads = [threading.Thread(target=lambda: results.append(
        launch_local(grid_cells, workers=2, say=lambda _: None))) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sum(r["finished"] for r in results) == 2  # each cell trained by exactly one launch
    assert all(r["failed"] == 0 for r in results)
    for cell in grid_cells:
        record = RunRecord(cell.run_dir)
        assert record.read_meta()["status"] == "finished"
        steps = [r["step"] for r in record.read_rows(record.train_path)]
        assert steps == ["5", "10"]  # written once, not interleaved by two trainers


def test_local_workers_spread_cuda_cells_over_the_visible_gpus(tmp_path: Path,
                                                               monkeypatch) -> None:
    """device=cuda cells: each worker slot's process sees one GPU of CUDA_VISIBLE_DEVICES, so
    two cells never share a GPU at once; their configs keep device=cuda."""
    import zsrl_bench.launch.local_workers as runner

    grid = tmp_path / "gpu.yaml"
    grid.write_text(GRID.replace("methods: [fb, not_a_method]", "methods: [fb]")
                    .replace("seeds: [0, 1]", "seeds: [0, 1, 2, 3]") + "  device: cuda\n")
    grid_cells = cells(load_grid(str(grid)), str(tmp_path / "results"), str(tmp_path))
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "5,7")
    lock, running, seen = threading.Lock(), set(), []

    class FakeWorker:  # stands in for subprocess.Popen: wait() "trains" the cell
        def __init__(self, argv, stdout, stderr, env, start_new_session=False):
            self.argv, self.env = argv, env

        def send_signal(self, signum: int) -> None:
            raise AssertionError("no signal was sent")

        def wait(self) -> int:
            gpu = self.env["CUDA_VISIBLE_DEVICES"]
            with lock:
                assert gpu not in running, f"GPU {gpu} given to two cells at once"
                running.add(gpu)
                seen.append(gpu)
            # seed 0 runs long: the free slot (GPU 7) takes seeds 1-3 one after another, which
            # a GPU chosen by cell index would get wrong
            config = config_from_json(self.argv[-1])  # what the worker would train
            time.sleep(0.6 if config.seed == 0 else 0.1)
            with lock:
                running.remove(gpu)
            assert config.device == "cuda"
            return 0

    monkeypatch.setattr(runner.subprocess, "Popen", FakeWorker)
    counts = launch_local(grid_cells, workers=2, say=lambda _: None)
    assert counts["finished"] == 4
    assert sorted(seen) == ["5", "7", "7", "7"]


def test_cells_per_gpu_packs_that_many_cells_on_each_gpu(tmp_path: Path, monkeypatch,
                                                        capsys: pytest.CaptureFixture) -> None:
    """cells_per_gpu=2: the dry run shows two worker slots per GPU; the launch runs up to two
    cells at once on each visible GPU, never three."""
    import zsrl_bench.launch.local_workers as runner

    grid = tmp_path / "gpu.yaml"
    grid.write_text(GRID.replace("methods: [fb, not_a_method]", "methods: [fb]")
                    .replace("seeds: [0, 1]", "seeds: [0, 1, 2, 3, 4, 5]") + "  device: cuda\n")
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "5,7")
    assert cli.main(["grid", f"grid={grid}", "cells_per_gpu=2", "dry_run=true",
                     f"results_root={tmp_path / 'results'}"]) == 0
    assert "GPU slots: GPU 5 <- worker 0, 1; GPU 7 <- worker 2, 3" in capsys.readouterr().err
    lock, running, peak = threading.Lock(), {"5": 0, "7": 0}, {"5": 0, "7": 0}

    class FakeWorker:  # stands in for subprocess.Popen: wait() "trains" the cell
        def __init__(self, argv, stdout, stderr, env, start_new_session=False):
            self.env = env

        def wait(self) -> int:
            gpu = self.env["CUDA_VISIBLE_DEVICES"]
            with lock:
                running[gpu] += 1
                peak[gpu] = max(peak[gpu], running[gpu])
            time.sleep(0.3)
            with lock:
                running[gpu] -= 1
            return 0

    monkeypatch.setattr(runner.subprocess, "Popen", FakeWorker)
    grid_cells = cells(load_grid(str(grid)), str(tmp_path / "results"), str(tmp_path))
    workers = default_workers(grid_cells, cells_per_gpu=2)
    assert workers == 4
    counts = launch_local(grid_cells, workers, say=lambda _: None, cells_per_gpu=2)
    assert counts["finished"] == 6 and peak == {"5": 2, "7": 2}


def test_cells_per_gpu_groups_cells_in_one_slurm_job(grid_file: Path, tmp_path: Path) -> None:
    from zsrl_bench.launch.cell import CellGroupJob

    results = tmp_path / "results"
    spec = load_grid(str(grid_file), {"cluster": "debug"})
    grid_cells = [c for c in cells(spec, str(results), str(tmp_path)) if c.method == "fb"]
    jobs = launch_slurm(spec, grid_cells, results, say=lambda _: None, cells_per_gpu=2)
    assert len(jobs) == 1
    job = jobs[0].submission().function
    assert isinstance(job, CellGroupJob) and [c.seed for c in job.configs] == [0, 1]


def test_status_lists_states(grid_file: Path, tmp_path: Path, data_root: Path,
                             capsys: pytest.CaptureFixture) -> None:
    results = tmp_path / "results"
    seed0, seed1 = fb_cells(grid_file, results, data_root)
    fake_record(seed1, "failed", "RuntimeError: boom")
    assert cli.main(["status", f"grid={grid_file}", f"results_root={results}"]) == 0
    out = capsys.readouterr().out
    assert "pending" in out and "failed" in out and "RuntimeError: boom" in out
    assert "unregistered" in out  # not_a_method is reported, not crashed on
    assert "total: 1 failed, 1 pending, 2 unregistered" in out


def test_submitit_debug_executor_runs_cells(grid_file: Path, tmp_path: Path,
                                            data_root: Path) -> None:
    results = tmp_path / "results"
    spec = load_grid(str(grid_file), {"cluster": "debug"})
    grid_cells = [c for c in cells(spec, str(results), str(data_root)) if c.method == "fb"][:1]
    jobs = launch_slurm(spec, grid_cells, results, say=lambda _: None)
    assert len(jobs) == 1
    assert jobs[0].result() == 0
    assert RunRecord(grid_cells[0].run_dir).read_meta()["status"] == "finished"
    # a requeue after preemption resubmits the same cell, which then resumes/finishes at once
    resubmission = jobs[0].submission().function.checkpoint()
    assert resubmission.function.config == grid_cells[0].config


def test_slurm_submission_script_carries_grid_resources(grid_file: Path, tmp_path: Path,
                                                        data_root: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    # A fake Slurm: `srun` exists, `sbatch` keeps the script and answers like Slurm does.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 0\n")
    (bin_dir / "sbatch").write_text(
        f"#!/bin/sh\ncp \"$1\" {tmp_path}/submitted.sh\necho 'Submitted batch job 4242'\n")
    for name in ("srun", "sbatch"):
        (bin_dir / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}:{__import__('os').environ['PATH']}")
    results = tmp_path / "results"
    spec = load_grid(str(grid_file), {"partition": "gpu", "gpus": 2, "time_min": 90,
                                      "array_parallelism": 1})
    grid_cells = [c for c in cells(spec, str(results), str(data_root)) if c.method == "fb"]
    jobs = launch_slurm(spec, grid_cells, results, say=lambda _: None)
    assert [j.job_id for j in jobs] == ["4242_0", "4242_1"]
    script = (tmp_path / "submitted.sh").read_text()
    for line in ("#SBATCH --partition=gpu", "#SBATCH --time=90", "#SBATCH --array=0-1%1",
                 "#SBATCH --cpus-per-task=8"):
        assert line in script, line
    assert "--gpus-per-node" not in script  # these cells run on the CPU: no GPU asked for
    for cell in grid_cells:
        cell.config.device = "cuda"
        shutil.rmtree(cell.run_dir, ignore_errors=True)
    launch_slurm(spec, grid_cells, results, say=lambda _: None)
    assert "#SBATCH --gpus-per-node=2" in (tmp_path / "submitted.sh").read_text()


def test_launcher_slurm_without_sbatch_is_one_line(tmp_path: Path, data_root: Path,
                                                  monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture) -> None:
    grid = write_truth_grid(tmp_path / "truth.yaml")
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    capsys.readouterr()
    assert cli.main(["grid", f"grid={grid}", "launcher=slurm", f"data_root={data_root}",
                     f"results_root={tmp_path / 'results'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no `sbatch` on this machine's PATH" in err[0], err
    assert not (tmp_path / "results").exists()


TRUTH_GRID = """
name: truth
methods: [fb]
domains: [{domain}]
datasets: [random]
seeds: [0]
source: local
train:
  steps: {steps}
  eval_every: {steps}
  eval_episodes: 1
  log_every: 2
  preset: tiny
  tasks: [stand]
  reward_set_size: 100
"""


def write_truth_grid(path: Path, steps: int = 4, domain: str = "walker",
                     reward_set_size: int = 100) -> Path:
    text = TRUTH_GRID.format(steps=steps, domain=domain)
    path.write_text(text.replace("reward_set_size: 100", f"reward_set_size: {reward_set_size}"))
    return path


def test_an_edited_grid_makes_its_records_stale(tmp_path: Path, data_root: Path,
                                                capsys: pytest.CaptureFixture) -> None:
    grid = write_truth_grid(tmp_path / "truth.yaml")
    roots = [f"results_root={tmp_path / 'results'}", f"data_root={data_root}"]
    assert cli.main(["grid", f"grid={grid}", "workers=1", *roots]) == 0
    write_truth_grid(grid, steps=8)  # the grid now asks for another experiment
    capsys.readouterr()
    assert cli.main(["status", f"grid={grid}", roots[0]]) == 0
    out = capsys.readouterr().out
    assert "stale" in out and "train.steps" in out and "train.eval_every" in out
    assert "%" not in out.splitlines()[1]  # no 4/8 (50%) of another config's steps
    assert cli.main(["grid", f"grid={grid}", "workers=1", *roots]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 cell(s) are stale" in err[0] and "on_stale=rerun" in err[0]
    assert cli.main(["grid", f"grid={grid}", "workers=1", "on_stale=keep", *roots]) == 0
    assert "'skipped_stale': 1" in capsys.readouterr().err
    code = cli.main(["report", f"grid={grid}", roots[0], "reps=200"])
    err = capsys.readouterr().err
    assert "leaving out 1 stale cell(s)" in err
    assert code == 2 and "no run" in err.lower()  # the only run was stale: nothing to report
    assert cli.main(["grid", f"grid={grid}", "workers=1", "on_stale=rerun", *roots]) == 0
    run = next((tmp_path / "results" / "runs").rglob("seed_0"))
    assert json.loads((run / "meta.json").read_text())["step"] == 8
    assert json.loads(run.with_name("seed_0.stale-1").joinpath("meta.json").read_text()
                      )["step"] == 4
    capsys.readouterr()
    assert cli.main(["status", f"grid={grid}", roots[0]]) == 0
    assert "finished" in capsys.readouterr().out


NO_TORCH_CHECK = """
import sys
from zsrl_bench.cli.app import main
codes = [main(["status", "grid={grid}", "results_root={results}"]),
         main(["report", "grid={grid}", "results_root={results}", "reps=50"])]
print("EXIT", codes, "TORCH", "torch" in sys.modules)
"""


def test_status_and_report_read_records_without_torch(tmp_path: Path, data_root: Path,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture) -> None:
    grid = write_truth_grid(tmp_path / "truth.yaml")
    results = tmp_path / "results"
    assert cli.main(["grid", f"grid={grid}", "workers=1", f"results_root={results}",
                     f"data_root={data_root}"]) == 0
    script = NO_TORCH_CHECK.format(grid=grid, results=results)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert "finished" in done.stdout and "one-page report" in done.stdout, done.stderr
    assert "EXIT [0, 0] TORCH False" in done.stdout, done.stdout + done.stderr
    capsys.readouterr()
    assert cli.main(["report", f"grid={grid}", f"results_root={results}", "reference=cql"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reference=cql: not a method of grid truth (fb)" in err[0]
    # what a cell states is checked without the method's code ...
    text = grid.read_text().replace("  preset: tiny\n", "  preset: tiny\n  agent: {lr_f: 0.5}\n")
    grid.write_text(text)
    cell = cells(load_grid(str(grid)), str(results), str(data_root))[0]
    assert cell_state(cell).state == "stale" and "algorithm.lr_f" in cell_state(cell).error
    # ... an override equal to what the record ran with is the same run ...
    recorded = yaml.safe_load(RunRecord(cell.run_dir).config_path.read_text())["algorithm"]
    grid.write_text(text.replace("lr_f: 0.5", f"lr_f: {recorded['lr_f']}"))
    cell = cells(load_grid(str(grid)), str(results), str(data_root))[0]
    assert cell_state(cell).state == cell_state(cell, exact=True).state == "finished"
    # ... and a method default changed since the record was written takes the exact check
    from algorithms.fb import FBConfig

    monkeypatch.setitem(FBConfig.PRESETS, "tiny", {**FBConfig.PRESETS["tiny"], "tau": 0.5})
    monkeypatch.setattr(registry, "_RESOLVED", {})
    assert cell_state(cell).state == "finished"
    exact = cell_state(cell, exact=True)
    assert exact.state == "stale" and "algorithm.tau" in exact.error


def test_a_cell_that_fails_at_start_up_is_recorded_failed(tmp_path: Path, data_root: Path,
                                                          capsys: pytest.CaptureFixture) -> None:
    # more reward samples than the dataset holds: known only once the run loads its data (a
    # task the domain lacks is refused before any cell starts: tests/test_hostile_sweeps.py)
    grid = write_truth_grid(tmp_path / "truth.yaml", reward_set_size=100_000_000)
    roots = [f"results_root={tmp_path / 'results'}", f"data_root={data_root}"]
    assert cli.main(["grid", f"grid={grid}", "workers=1", *roots]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "1 cell(s) failed (1 failed on their input" in err and "each error says" in err
    assert cli.main(["status", f"grid={grid}", roots[0]]) == 0
    row = capsys.readouterr().out.splitlines()[1]
    assert "failed" in row and "exceeds the dataset's" in row
    meta = json.loads(next((tmp_path / "results" / "runs").rglob("meta.json")).read_text())
    assert meta["status"] == "failed" and meta["exit_code"] == 2


def test_a_cell_takes_one_route_locally_and_on_slurm(tmp_path: Path, data_root: Path) -> None:
    # the same failing cell, once by a local worker and once as the job a Slurm node runs
    # (submitit's debug executor would stop in pdb on a failure), ends with the same record:
    # one route (launch/cell.py), one failure path
    grid = write_truth_grid(tmp_path / "truth.yaml", domain="jaco")
    metas = []
    for launcher, results in (("local", tmp_path / "local"), ("slurm", tmp_path / "slurm")):
        spec = load_grid(str(grid), {"cluster": "debug"})
        cell = cells(spec, str(results), str(data_root))[0]
        if launcher == "local":
            assert launch_local([cell], workers=1, say=lambda _: None)["failed"] == 1
        else:
            with pytest.raises(RunFailed, match="exit code 2: unknown task 'stand'"):
                CellJob(cell.config)()
        meta = RunRecord(cell.run_dir).read_meta()
        metas.append({k: meta.get(k) for k in ("status", "exit_code", "error")})
    assert metas[0] == metas[1] and metas[0]["status"] == "failed"
    assert metas[0]["exit_code"] == 2 and "unknown task 'stand'" in metas[0]["error"]


def test_runs_of_one_cell_from_two_sources_are_different_cells(tmp_path: Path,
                                                                data_root: Path,
                                                                capsys: pytest.CaptureFixture
                                                                ) -> None:
    grid = write_truth_grid(tmp_path / "truth.yaml")
    results = tmp_path / "results"
    assert cli.main(["grid", f"grid={grid}", "workers=1", f"results_root={results}",
                     f"data_root={data_root}"]) == 0
    local = next(results.rglob("seed_0"))
    exorl = Path(str(local).replace("local-random", "exorl-random"))
    shutil.copytree(local, exorl)  # the same cell names, trained on the "exorl" source
    for name in ("config.yaml", "meta.json"):
        path = exorl / name
        path.write_text(path.read_text().replace("local", "exorl"))
    capsys.readouterr()
    assert cli.main(["report", f"grid={grid}", f"results_root={results}", "reps=200"]) == 0
    from analysis.store import load_store

    wanted = [("fb", "walker", "random", "full", 0, "exorl")]
    assert list(load_store(results, wanted).runs["source"]) == ["exorl"]


def test_grid_prints_progress_lines_for_running_cells(tmp_path: Path, data_root: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    grid = write_truth_grid(tmp_path / "truth.yaml", steps=1500)
    grid.write_text(grid.read_text().replace("log_every: 2", "log_every: 50"))
    assert cli.main(["grid", f"grid={grid}", "workers=1", "progress_every=0.3",
                     f"results_root={tmp_path / 'results'}", f"data_root={data_root}"]) == 0
    err = capsys.readouterr().err
    assert "each cell's output: <run_dir>/train.log" in err
    lines = [line for line in err.splitlines() if line.startswith("[progress] ")]
    assert lines, err
    running = [line for line in lines if ": running " in line]
    assert running and all("/1500 (" in line and "upd/s" in line for line in running)


def test_a_worker_given_a_broken_config_says_so_in_one_line() -> None:
    done = subprocess.run([sys.executable, "-m", "zsrl_bench.launch.cell", '{"seed": "x"'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().startswith("cell: error: cell config:"), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_grid_of_another_protocol_is_refused(tmp_path: Path) -> None:
    from zsrl_bench.records.runs import PROTOCOL_VERSION

    grid = tmp_path / "old.yaml"
    grid.write_text(TRUTH_GRID.format(steps=4, domain="walker") + "protocol: 1\n")
    with pytest.raises(UserError, match=r"states protocol 1, this harness runs protocol "
                                        rf"{PROTOCOL_VERSION} \(CHANGELOG.md"):
        load_grid(str(grid))
    for name in ("paper_full", "paper_100k", "demo", "zero_shot_rl_full"):  # shipped: stated
        assert load_grid(name).protocol == PROTOCOL_VERSION


def test_a_grid_names_its_report_reference(tmp_path: Path) -> None:
    """`reference:` (what `zsrl report reference=auto` normalises by) must be a grid method."""
    assert load_grid("zero_shot_rl_full").reference == "cql"
    assert load_grid("paper_full").reference is None
    path = tmp_path / "ref.yaml"
    path.write_text("name: ref\nmethods: [fb, hilp]\nreference: cql\ndomains: [walker]\n"
                    "datasets: [rnd]\nseeds: [0]\n")
    with pytest.raises(ConfigError, match=r"reference 'cql' is not one of the grid's methods"):
        load_grid(str(path))
