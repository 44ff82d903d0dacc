"""The td_jepa_public methods (TD-JEPA, TD-JEPA sym, RLDP, BYOL, BYOL-gamma, ICVF): their method
pages' launcher tables hold the code's values, each trains and re-evaluates through the CLI at
its tiny preset, the unbuilt options are refused, and those that learn the toy MDP do."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml

from tests.agent_checks import one_thread  # noqa: F401 (fixture)
from tests.test_toy_learning import toy_goal_rows, train, zero_shot_return
from tests.toy_mdp import ACTION_DIM, OBS_DIM, TASKS, random_policy_return, toy_dataset
from zsrl_bench import cli
from zsrl_bench.agents import registry

ROOT = Path(__file__).resolve().parents[1]
PAGES = {"td_jepa": ("td_jepa", "td_jepa_sym"), "rldp": ("rldp",),
         "byol": ("byol", "byol_gamma"), "icvf": ("icvf",)}
NEW_METHODS = [name for names in PAGES.values() for name in names]
SECTION = "## The launcher's values"
OPTION = re.compile(r"^(\w+): (\w+)=(\S+)(?: \((\w+)\))?$")


def cell_value(text: str) -> Any:
    """A cell's value as YAML reads it, with 1e-06 a float (YAML 1.1 wants a dot)."""
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def launcher_rows(page: str) -> list[tuple[str, str, Any, str]]:
    """(method, field, value, domain) of each row's "option here" cell."""
    text = (ROOT / "docs" / "methods" / f"{page}.md").read_text()
    assert SECTION in text, f"docs/methods/{page}.md has no {SECTION!r} section"
    section = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or cells[0] in ("reference key", "---"):
            continue
        match = OPTION.match(cells[3])
        assert match, f"docs/methods/{page}.md: option cell {cells[3]!r} is not 'method: f=v'"
        method, field, value, domain = match.groups()
        rows.append((method, field, cell_value(value), domain or "walker"))
    assert len(rows) >= 8, page
    return rows


@pytest.mark.parametrize("page", sorted(PAGES))
def test_method_pages_state_the_codes_launcher_values(page: str) -> None:
    for method, field, value, domain in launcher_rows(page):
        assert method in PAGES[page], (page, method)
        cfg = registry.method_config(method, domain, "rnd", "full", None, {})
        assert getattr(cfg, field) == value, (page, method, field, domain)


def test_only_the_point_mass_maze_changes_the_launcher_values() -> None:
    for name in NEW_METHODS:
        walker = registry.method_config(name, "walker", "rnd", "full", None, {})
        maze = registry.method_config(name, "point_mass_maze", "rnd", "full", None, {})
        assert (walker.gamma, walker.lr_actor) == (0.98, 1e-4)
        assert (maze.gamma, maze.lr_actor) == (0.99, 1e-6)
        assert walker.batch_size == 1024 and walker.z_dim == 50


@pytest.mark.parametrize("name", NEW_METHODS)
def test_trains_and_reevaluates_on_walker_through_the_cli(name: str, collected_root: Path,
                                                          tmp_path: Path) -> None:
    run = tmp_path / name
    args = ["train", f"algorithm={name}", "domain=walker", "dataset=random", "source=local",
            "steps=4", "eval_every=4", "eval_episodes=1", "log_every=2", "preset=tiny",
            "tasks=[stand]", "reward_set_size=100", "progress=false", f"run_dir={run}",
            f"data_root={collected_root}"]
    assert cli.main(args) == 0
    assert (run / "eval.csv").exists()
    assert cli.main(["eval", f"run_dir={run}"]) == 0


def test_unbuilt_options_are_refused_with_their_reason() -> None:
    rldp = registry.get("rldp")
    with pytest.raises(ValueError, match="prediction_steps=5 is not built"):
        rldp.agent_cls(rldp.config_cls(prediction_steps=5), OBS_DIM, ACTION_DIM, "cpu", 0)
    icvf = registry.get("icvf")
    with pytest.raises(ValueError, match="left_dim=64 must equal z_dim=50"):
        icvf.agent_cls(icvf.config_cls(left_dim=64), OBS_DIM, ACTION_DIM, "cpu", 0)


_W = 64
_LATENT = dict(z_dim=32, batch_size=256, lr_actor=1e-3, gamma=0.9, actor_hidden_dim=_W)
_SF = dict(left_dim=32, left_hidden_dim=_W, features_hidden_dim=_W, sf_hidden_dim=_W,
           predictor_hidden_dim=_W, lr_sf=1e-3, lr_features=1e-3, lr_predictor=1e-3,
           sf_tau=0.05, features_tau=0.05)
# (updates, settings): larger rates and taus than the references' for a short budget. Agent
# seeds 0-2 give returns of 22.9 / 23.0 above the random policy (~4) on both tasks for all
# three. TD-JEPA (12.3 / 7.8 after 1000 updates), its symmetric variant and ICVF (-3.9 / 13.2)
# do not learn this MDP in a test's budget, so they are not here.
TOY_SETTINGS: dict[str, tuple[int, dict[str, Any]]] = {
    "rldp": (300, dict(left_dim=32, left_hidden_dim=_W, b_hidden_dim=_W, f_hidden_dim=_W,
                       predictor_hidden_dim=_W, lr_f=1e-3, lr_b=1e-3, f_tau=0.05, b_tau=0.05)),
    "byol": (1000, _SF),
    "byol_gamma": (1000, {**_SF, "future": 0.9}),
}


@pytest.mark.usefixtures("one_thread")
@pytest.mark.parametrize("name", sorted(TOY_SETTINGS))
def test_zero_shot_beats_random_policy_on_the_toy_mdp(name: str) -> None:
    torch.manual_seed(0)
    data = toy_dataset(20_000, seed=0)
    n_updates, settings = TOY_SETTINGS[name]
    spec = registry.get(name)
    cfg = spec.config_cls(**{**_LATENT, **settings})
    agent = spec.agent_cls(cfg, OBS_DIM, ACTION_DIM, "cpu", 0)
    agent.prepare(toy_goal_rows(data))
    metrics = train(agent, data, n_updates=n_updates, batch_size=cfg.batch_size, seed=0)
    assert all(torch.isfinite(v) for v in metrics.values())
    for task in TASKS:
        agent_return = zero_shot_return(agent, data, task, n_labels=2000)
        assert agent_return > random_policy_return(task) + 10.0, (name, task, agent_return)
