"""`zsrl export`: a run's checkpoint as config.json + model.safetensors + a model card, and
`ZeroShotPolicy.from_pretrained`, which acts as the checkpoint does without the trainer."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from zsrl_bench import cli
from zsrl_bench.training.policy import ZeroShotPolicy

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def walker_root(collected_root: Path) -> Path:
    """The session's collected walker data (conftest), read only."""
    return collected_root


def train(name: str, root: Path, run: Path) -> None:
    assert cli.main(["train", f"algorithm={name}", "domain=walker", "dataset=random",
                     "source=local", "preset=tiny", "steps=4", "eval_every=2", "log_every=2",
                     "eval_episodes=1", "tasks=[stand,walk]", "reward_set_size=200",
                     "progress=false", f"run_dir={run}", f"data_root={root}"]) == 0


def export(run: Path, out: Path, *extra: str) -> int:
    return cli.main(["export", f"run_dir={run}", f"out={out}", *extra])


@pytest.fixture(scope="module")
def fb_export(walker_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("fb")
    run, out = base / "run", base / "fb_walker"
    train("fb", walker_root, run)
    assert export(run, out) == 0
    return run, out


def test_the_folder_holds_config_weights_and_a_model_card(fb_export: tuple[Path, Path]) -> None:
    run, out = fb_export
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "config.json",
                                                      "model.safetensors"]
    config = json.loads((out / "config.json").read_text())
    meta = json.loads((run / "meta.json").read_text())
    assert config["format"] == "zsrl-bench-policy" and config["algorithm"] == "fb"
    assert config["step"] == 4 and config["tasks"] == ["stand", "walk"]
    assert config["context_kind"] == "rewards" and config["z_dim"] == 8  # the tiny preset's
    assert config["provenance"]["git_commit"] == meta["git_commit"]
    final = json.loads((run / "final.json").read_text())
    assert config["scores"]["last"]["tasks"]["stand"] == final["last"]["tasks"]["stand"]["iqm"]
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlibrary_name: zsrl-bench\n")  # the Hub's model-card metadata
    assert "ZeroShotPolicy.from_pretrained(\"fb_walker\")" in card
    assert f"{final['last']['domain_score']:.1f}" in card
    assert not list(out.parent.glob(".fb_walker.*"))  # no staging folder left


def test_from_pretrained_acts_as_the_checkpoint_in_a_fresh_process(
        fb_export: tuple[Path, Path], tmp_path: Path) -> None:
    run, out = fb_export
    loaded = ZeroShotPolicy.load(run)
    gen = torch.Generator().manual_seed(3)
    samples = torch.randn(64, loaded.obs_dim, generator=gen).numpy()
    rewards = torch.rand(64, generator=gen).numpy()
    obs = torch.randn(5, loaded.obs_dim, generator=gen).numpy()
    np.savez(tmp_path / "inputs.npz", samples=samples, rewards=rewards, obs=obs)
    # the same CPU threads as this process: bit for bit holds for one kernel configuration
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        import torch
        from zsrl_bench.training.policy import ZeroShotPolicy

        torch.set_num_threads({torch.get_num_threads()})

        inputs = np.load({str(tmp_path / "inputs.npz")!r})
        policy = ZeroShotPolicy.from_pretrained({str(out)!r})
        z = policy.infer_z(observations=inputs["samples"], rewards=inputs["rewards"])
        actions = policy.act(inputs["obs"], z)
        np.savez({str(tmp_path / "outputs.npz")!r}, z=z.numpy(), actions=actions)
        print("trainer imported:", "zsrl_bench.training.trainer" in sys.modules)
        print("datasets imported:", "zsrl_bench.data.dataset" in sys.modules)
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "trainer imported: False" in done.stdout
    assert "datasets imported: False" in done.stdout
    outputs = np.load(tmp_path / "outputs.npz")
    z = loaded.infer_z(observations=samples, rewards=rewards)
    assert np.array_equal(outputs["z"], z.numpy())  # bit for bit
    assert np.array_equal(outputs["actions"], loaded.act(obs, z))
    # negative control: other samples give another z and other actions
    other = loaded.infer_z(observations=samples, rewards=1.0 - rewards)
    assert not np.array_equal(loaded.act(obs, other), outputs["actions"])


@pytest.mark.parametrize("name", ["td3", "breeze"])
def test_a_single_task_and_a_sampling_policy_act_as_their_checkpoints(
        name: str, walker_root: Path, tmp_path: Path) -> None:
    """TD3: z from a task name; BREEZE: act() draws candidates from its own generator, which
    the export carries, so the first actions after loading agree too."""
    run, out = tmp_path / "run", tmp_path / "model"
    train(name, walker_root, run)
    assert export(run, out) == 0
    loaded, exported = ZeroShotPolicy.load(run), ZeroShotPolicy.from_pretrained(out)
    obs = torch.randn(3, loaded.obs_dim, generator=torch.Generator().manual_seed(1)).numpy()
    if name == "td3":
        z_loaded, z_exported = loaded.infer_z(task="walk"), exported.infer_z(task="walk")
    else:
        samples = obs.repeat(20, axis=0)
        z_loaded = loaded.infer_z(observations=samples, rewards=np.linspace(0, 1, 60))
        z_exported = exported.infer_z(observations=samples, rewards=np.linspace(0, 1, 60))
    assert torch.equal(z_loaded, z_exported)
    for _ in range(2):  # two calls: the acting generator's stream stays in step
        assert np.array_equal(loaded.act(obs, z_loaded), exported.act(obs, z_exported))


def test_an_existing_folder_is_kept_unless_overwrite(fb_export: tuple[Path, Path],
                                                     capsys: pytest.CaptureFixture) -> None:
    run, out = fb_export
    before = (out / "model.safetensors").read_bytes()
    assert export(run, out) == 2
    assert "overwrite=true" in capsys.readouterr().err.strip().splitlines()[-1]
    assert (out / "model.safetensors").read_bytes() == before
    assert export(run, out, "overwrite=true") == 0
    assert (out / "model.safetensors").read_bytes() == before  # same checkpoint, same bytes


def test_a_broken_folder_is_one_line(fb_export: tuple[Path, Path], tmp_path: Path) -> None:
    from zsrl_bench.core.errors import UserError

    _, out = fb_export
    with pytest.raises(UserError, match="no config.json"):
        ZeroShotPolicy.from_pretrained(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    config = json.loads((out / "config.json").read_text())
    config["method_config"]["z_dim"] = 16  # tensors of another config
    (broken / "config.json").write_text(json.dumps(config))
    (broken / "model.safetensors").write_bytes((out / "model.safetensors").read_bytes())
    with pytest.raises(UserError, match="does not load into fb"):
        ZeroShotPolicy.from_pretrained(broken)
    with pytest.raises(ValueError, match="no dataset rows to label"):
        ZeroShotPolicy.from_pretrained(out).infer_z(reward=lambda physics: 0.0)


def test_out_may_not_overlap_the_run_nor_replace_other_files(
        fb_export: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """overwrite=true replaces an export, never the run or a folder of other files."""
    run, _ = fb_export
    for out in (run, run.parent, run / "model"):
        assert export(run, out, "overwrite=true") == 2
        assert "overlaps the run" in capsys.readouterr().err.strip().splitlines()[-1]
    assert (run / "checkpoints" / "latest.pt").is_file()
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep me")
    assert export(run, other, "overwrite=true") == 2
    assert "holds other files than a zsrl export" in capsys.readouterr().err
    assert (other / "mine.txt").read_text() == "keep me"


def test_export_needs_the_checkpoint_not_the_dataset(walker_root: Path, tmp_path: Path) -> None:
    """The widths come from the domain table: a run whose data has moved still exports."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(walker_root, data)
    run = tmp_path / "run"
    train("fb", data, run)
    shutil.rmtree(data)
    assert export(run, tmp_path / "model") == 0
    assert json.loads((tmp_path / "model" / "config.json").read_text())["obs_dim"] == 24
