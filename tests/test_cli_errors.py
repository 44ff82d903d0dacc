"""Bad input through the ``zsrl`` CLI: exit code 2 and one clear line on stderr; atomic writes."""

from __future__ import annotations

import json
import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from zsrl_bench.cli.app import main
from zsrl_bench.data import exorl
from zsrl_bench.data.exorl import episode_files, read_episode, write_episode


def run_cli(capsys, *args: str) -> str:
    """Run ``zsrl args``, expect exit code 2, return the single stderr line."""
    capsys.readouterr()
    assert main(list(args)) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def put_dataset(src: Path, root: Path, domain: str, name: str = "random") -> Path:
    dst = root / "local" / domain / name
    shutil.copytree(src / "buffer", dst / "buffer")
    return dst


def test_missing_dataset_folder(capsys, tmp_path):
    line = run_cli(capsys, "relabel", "domain=walker", "dataset=nothing", f"data_root={tmp_path}")
    assert line.startswith("zsrl relabel: error: ")
    assert str(tmp_path / "local" / "walker" / "nothing" / "buffer") in line
    assert "zsrl collect" in line and "official ExORL files" in line


def test_empty_buffer_is_a_missing_dataset(capsys, tmp_path):
    (tmp_path / "local" / "jaco" / "random" / "buffer").mkdir(parents=True)
    line = run_cli(capsys, "relabel", "domain=jaco", f"data_root={tmp_path}")
    assert "no dataset at" in line and "zsrl collect" in line


@pytest.mark.parametrize("damage", ["garbage", "truncated", "bad_deflate"])
def test_corrupt_episode_file_is_named(capsys, tmp_path, collected, damage):
    dataset = put_dataset(collected["walker"], tmp_path, "walker")
    victim = episode_files(dataset)[1]
    data = victim.read_bytes()
    if damage == "garbage":
        victim.write_bytes(b"this is not an npz file" * 50)
    elif damage == "truncated":
        victim.write_bytes(data[: len(data) // 2])
    else:  # an invalid deflate block header at the start of the physics member's data
        broken = bytearray(data)
        with zipfile.ZipFile(victim) as archive:
            offset = archive.getinfo("physics.npy").header_offset
        name_len, extra_len = struct.unpack("<HH", data[offset + 26: offset + 30])
        broken[offset + 30 + name_len + extra_len] = 0b111  # BFINAL 1, BTYPE 11 (reserved)
        victim.write_bytes(bytes(broken))
    line = run_cli(capsys, "relabel", "domain=walker", f"data_root={tmp_path}")
    assert line.startswith("zsrl relabel: error: ")
    assert str(victim) in line
    assert "corrupt or truncated" in line


def test_corrupt_file_named_when_loading(tmp_path, collected):
    from zsrl_bench.data.dataset import load_raw
    from zsrl_bench.envs import get_domain

    dataset = put_dataset(collected["walker"], tmp_path, "walker")
    victim = episode_files(dataset)[0]
    victim.write_bytes(victim.read_bytes()[:1000])
    with pytest.raises(exorl.DatasetError, match="corrupt or truncated") as err:
        load_raw(dataset, get_domain("walker").spec)
    assert str(victim) in str(err.value)


def test_walker_data_under_quadruped_domain(capsys, tmp_path, collected):
    dataset = put_dataset(collected["walker"], tmp_path, "quadruped")
    # collect with a full dataset only loads it: the load checks the observation width.
    line = run_cli(capsys, "collect", "domain=quadruped", "episodes=1", f"data_root={tmp_path}")
    assert line.startswith("zsrl collect: error: ")
    assert "observation width 24" in line and "(78)" in line and str(dataset) in line
    line = run_cli(capsys, "relabel", "domain=quadruped", f"data_root={tmp_path}")
    assert "physics width 18" in line and "(57)" in line


def test_hand_written_narrow_observations(capsys, tmp_path, collected):
    dataset = put_dataset(collected["walker"], tmp_path, "walker")
    path = episode_files(dataset)[0]
    episode = read_episode(path)
    episode["observation"] = episode["observation"][:, :20]
    write_episode(path, episode)
    line = run_cli(capsys, "collect", "domain=walker", "episodes=2", f"data_root={tmp_path}")
    assert "observation width 20" in line and "(24)" in line and str(path) in line


def test_unknown_domain_task_policy(capsys, tmp_path):
    line = run_cli(capsys, "collect", "domain=hopper", f"data_root={tmp_path}")
    assert line.startswith("zsrl collect: error: ")
    assert "'hopper'" in line and "walker" in line and "quadruped" in line and "jaco" in line
    line = run_cli(capsys, "relabel", "domain=walker", "tasks=[stand,backflip]",
                   f"data_root={tmp_path}")
    assert "'backflip'" in line
    assert all(task in line for task in ("stand", "walk", "run", "flip"))
    line = run_cli(capsys, "relabel", "domain=jaco", "tasks=[reach_middle]",
                   f"data_root={tmp_path}")
    assert "reach_top_left" in line and "reach_bottom_right" in line
    line = run_cli(capsys, "collect", "domain=walker", "policy=expert", f"data_root={tmp_path}")
    assert "'expert'" in line and "random" in line
    assert not (tmp_path / "local").exists()  # nothing was created for the failed commands


def test_unknown_option_key(capsys):
    line = run_cli(capsys, "collect", "episodez=3")
    assert line.startswith("zsrl collect: error: ")
    assert "episodez" in line and "episodes" in line and "domain" in line


def test_bad_value_type(capsys):
    line = run_cli(capsys, "collect", "episodes=many")
    assert line.startswith("zsrl collect: error: ") and "many" in line


def test_argument_not_key_value(capsys):
    line = run_cli(capsys, "relabel", "walker")
    assert line.startswith("zsrl relabel: error: ")
    assert "'walker'" in line and "key=value" in line


def test_unknown_command(capsys):
    line = run_cli(capsys, "colect")
    assert "'colect'" in line and "collect" in line and "relabel" in line


def test_interrupted_write_leaves_no_partial_file(tmp_path, monkeypatch):
    buffer = tmp_path / "buffer"
    path = buffer / "20240101T000000_0_3.npz"
    old = {k: np.full((4, 2), 1.0, np.float32) for k in exorl.KEYS}
    write_episode(path, old)
    old_bytes = path.read_bytes()
    new = {k: np.full((4, 2), 2.0, np.float32) for k in exorl.KEYS}
    real_savez = np.savez_compressed

    def savez_then_fail(handle, **arrays):
        real_savez(handle, **arrays)  # bytes hit the temp file ...
        handle.write(b"partial")
        raise KeyboardInterrupt  # ... then the process is interrupted

    monkeypatch.setattr(np, "savez_compressed", savez_then_fail)
    with pytest.raises(KeyboardInterrupt):
        write_episode(path, new)
    with pytest.raises(KeyboardInterrupt):
        write_episode(buffer / "20240101T000001_1_3.npz", new)
    monkeypatch.undo()
    assert sorted(p.name for p in buffer.glob("*.npz")) == [path.name]
    assert list(buffer.iterdir()) == [path]  # no temp file left behind either
    assert path.read_bytes() == old_bytes
    np.testing.assert_array_equal(read_episode(path)["physics"], old["physics"])


TRAIN = ("train", "algorithm=fb", "domain=walker", "dataset=random", "source=local",
         "preset=tiny", "steps=4", "eval_every=4", "eval_episodes=1", "tasks=[stand]",
         "reward_set_size=100", "progress=false")


@pytest.mark.parametrize("option", ["steps=-1", "steps=0", "eval_every=0", "eval_episodes=0",
                                    "log_every=0", "reward_set_size=0", "checkpoint_every=0",
                                    "subsample=0"])
def test_counts_must_be_positive(capsys, tmp_path, option):
    key, value = option.split("=")
    line = run_cli(capsys, *TRAIN, option, f"run_dir={tmp_path / 'run'}",
                   f"data_root={tmp_path}")
    assert line == f"zsrl train: error: {key}={value}: must be an integer >= 1"
    assert not (tmp_path / "run" / "meta.json").exists()  # nothing was marked finished


@pytest.mark.parametrize("option,expected", [
    ("agent.batch_size=100000", "batch_size=100000 (agent.batch_size=) must be between 1 and "
                                "the dataset's"),
    ("reward_set_size=100000", "reward_set_size=100000 exceeds the dataset's"),
])
def test_batch_and_reward_set_must_fit_the_dataset(capsys, tmp_path, collected_root, option,
                                                   expected):
    args = [a for a in TRAIN if not a.startswith("reward_set_size")]
    line = run_cli(capsys, *args, option, f"run_dir={tmp_path / 'run'}",
                   f"data_root={collected_root}")
    assert expected in line and "transitions" in line


def test_collect_episodes_must_be_positive(capsys, tmp_path):
    line = run_cli(capsys, "collect", "domain=walker", "episodes=-1", f"data_root={tmp_path}")
    assert line == "zsrl collect: error: episodes=-1: must be an integer >= 1"
    assert not (tmp_path / "local").exists()


def test_help_and_option_errors_do_not_import_torch():
    """`zsrl --help` and a bad count answer without the heavy imports (torch, dm_control)."""
    import subprocess
    import sys

    code = ("import sys; from zsrl_bench.cli import main; main(['--help']); "
            "main(['train', 'steps=-1']); main(['status', 'grid=nope']); "
            "print('torch' in sys.modules, 'dm_control' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False False"
    assert "steps=-1: must be an integer >= 1" in out.stderr


def test_type_errors_name_the_key(capsys, tmp_path):
    line = run_cli(capsys, "train", "seed=abc", f"data_root={tmp_path}")
    assert line == "zsrl train: error: seed: Value 'abc' of type 'str' could not be converted " \
                   "to Integer"
    line = run_cli(capsys, "train", "agent.lr_f=abc", f"data_root={tmp_path}")
    assert "agent override for fb: lr_f: Value 'abc'" in line
    line = run_cli(capsys, "train", "agent.lr=abc", f"data_root={tmp_path}")
    assert "unknown option 'agent.lr'; known agent options: batch_size, z_dim" in line


def test_duplicate_yaml_key_in_a_grid_names_file_and_lines(capsys, tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("name: x\nmethods: [fb]\nmethods: [fb]\n")
    line = run_cli(capsys, "grid", f"grid={path}", "dry_run=true")
    assert line.startswith(f"zsrl grid: error: {path}: while constructing a mapping")
    assert "found duplicate key methods" in line and "line 3" in line


def test_corrupt_meta_json_under_status_is_one_line(capsys, tmp_path):
    grid = tmp_path / "g.yaml"
    grid.write_text("name: g\nmethods: [fb]\ndomains: [walker]\ndatasets: [random]\n"
                    "seeds: [0]\nsource: local\ntrain: {steps: 4}\n")
    assert main(["grid", f"grid={grid}", "dry_run=true", f"results_root={tmp_path}"]) == 0
    capsys.readouterr()
    run_dir = tmp_path / "runs" / "walker" / "local-random" / "full" / "fb" / "seed_0"
    run_dir.mkdir(parents=True)
    (run_dir / "meta.json").write_text('{"status": "fini')
    line = run_cli(capsys, "status", f"grid={grid}", f"results_root={tmp_path}")
    assert line.startswith(f"zsrl status: error: {run_dir / 'meta.json'}: not valid JSON")
    assert "delete the run directory" in line


def test_full_disk_while_collecting_is_one_line_and_leaves_no_partial_file(capsys, tmp_path,
                                                                           monkeypatch):
    import errno

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "episode.npz"))

    monkeypatch.setattr(exorl.np, "savez_compressed", full)
    capsys.readouterr()
    # a full disk is the user's to fix, like any unusable path: exit 2 (issue 38)
    assert main(["collect", "domain=walker", "episodes=1", f"data_root={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("zsrl collect: error: No space left on device")
    assert "the disk is full" in err[0]
    assert not list((tmp_path / "local" / "walker" / "random" / "buffer").glob("*.npz"))


def test_ctrl_c_stops_training_cleanly_and_the_run_resumes(tmp_path, collected_root):
    import os
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    args = [sys.executable, "-m", "zsrl_bench.cli", "train", "algorithm=fb", "domain=walker",
            "dataset=random", "source=local", "preset=tiny", "steps=200000", "eval_every=100000",
            "checkpoint_every=50", "log_every=50", "eval_episodes=1", "tasks=[stand]",
            "reward_set_size=100", "progress=false", f"run_dir={run}",
            f"data_root={collected_root}"]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (run / "checkpoints" / "latest.pt").is_file() and time.time() < deadline:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    lines = [line for line in err.strip().splitlines() if not line.startswith("preset=")]
    assert lines == ["zsrl train: interrupted (SIGINT); rerun the same command to resume (a "
                     "run continues from its last checkpoint)"]
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["step"] >= 50  # resumable, not failed


def test_collect_refuses_a_folder_holding_another_domains_episode(capsys, tmp_path, collected):
    buffer = tmp_path / "local" / "quadruped" / "random" / "buffer"
    buffer.mkdir(parents=True)
    foreign = episode_files(collected["walker"])[0]
    shutil.copy(foreign, buffer / foreign.name)
    line = run_cli(capsys, "collect", "domain=quadruped", "episodes=2", f"data_root={tmp_path}")
    assert line.startswith(f"zsrl collect: error: {buffer / foreign.name}: observation width "
                           f"24 is not quadruped's (78)")
    assert [p.name for p in buffer.iterdir()] == [foreign.name]  # nothing collected or marked
    assert not (buffer.parent / "meta.json").exists()


def test_training_on_a_dataset_with_nan_names_the_file(capsys, tmp_path, collected):
    dataset = put_dataset(collected["walker"], tmp_path, "walker")
    path = episode_files(dataset)[0]
    episode = read_episode(path)
    episode["observation"][3, 2] = np.nan
    write_episode(path, episode)
    line = run_cli(capsys, *TRAIN, f"run_dir={tmp_path / 'run'}", f"data_root={tmp_path}")
    assert line == f"zsrl train: error: {path}: observation row 3 is not finite (NaN or inf); " \
                   f"remove or re-collect this episode"


def test_a_run_records_an_untracked_source_file(tmp_path, collected_root):
    import json
    import subprocess

    repo = Path(__file__).resolve().parents[1]  # the tests run in a git checkout (as CI's)
    assert subprocess.run(["git", "rev-parse"], cwd=repo, capture_output=True).returncode == 0
    runs = {}
    extra = repo / "algorithms" / "_untracked_provenance_probe.py"
    try:
        for name in ("without", "with"):
            if name == "with":
                extra.write_text("# a new method file git does not know yet\n")
            assert main([*TRAIN, f"run_dir={tmp_path / name}",
                         f"data_root={collected_root}"]) == 0
            runs[name] = json.loads((tmp_path / name / "meta.json").read_text())
    finally:
        extra.unlink(missing_ok=True)
    assert runs["with"]["git_commit"].endswith("-dirty")
    assert runs["with"]["git_diff_sha256"] not in (None, runs["without"]["git_diff_sha256"])


@pytest.mark.parametrize("args", [("grid", "workers=0"), ("report", "reps=0"),
                                  ("relabel", "workers=0"), ("collect", "threads=0")])
def test_other_counts_must_be_positive(capsys, args):
    command, option = args
    key, value = option.split("=")
    assert run_cli(capsys, command, option) == \
        f"zsrl {command}: error: {key}={value}: must be an integer >= 1"
