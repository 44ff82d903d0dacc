"""The registry, `zsrl algorithms`, and the README's add-a-method example (run for real)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.readme_method import registered_readme_method
from zsrl_bench import cli
from zsrl_bench.agents import registry
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.plugins import declared_names, names_in_source
from zsrl_bench.data.collect import collect
from zsrl_bench.training.trainer import TrainConfig, Trainer


def test_algorithms_command_lists_fb(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["algorithms"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^fb\s+Forward-backward", out, re.M)


def test_unknown_algorithm_lists_known() -> None:
    with pytest.raises(UserError, match=r"unknown algorithm 'nope'; known: .*fb"):
        registry.get("nope")


def test_registering_a_name_twice_is_refused() -> None:
    spec = registry.get("fb")

    class Other(spec.agent_cls):  # type: ignore[misc, valid-type]
        pass

    with pytest.raises(ValueError, match="registered twice"):
        registry.register("fb", spec.config_cls)(Other)


def test_the_plugins_names_read_from_source_are_the_registered_ones() -> None:
    # `zsrl status` reads them without importing torch: the two lists must agree
    assert sorted(declared_names()) == registry.names()
    assert names_in_source('@register("a", C)\nclass A: ...\nreg.register("b")(B)\n'
                           'register(name)(C)\nprint("register")\n') == ["a", "b"]


def test_a_plugin_name_computed_at_run_time_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = registry.get("fb")
    hidden = type("Hidden", (spec.agent_cls,), {"__module__": "algorithms.fb"})
    monkeypatch.setitem(registry._REGISTRY, "fb_" + "computed",
                        registry.AlgorithmSpec("fb_computed", spec.config_cls, hidden, ""))
    with pytest.raises(UserError, match=r"'fb_computed' \(algorithms.fb\): write its name as a "
                                        r"string literal"):
        registry._check_declared()


def test_readme_example_method_trains_through_the_harness(tmp_path: Path) -> None:
    with registered_readme_method(tmp_path) as name:
        assert name in registry.names()
        root = tmp_path / "data"
        collect("walker", "random", 1, root, seed=0)
        cfg = TrainConfig(algorithm=name, domain="walker", dataset="random", source="local",
                          steps=4, eval_every=4, eval_episodes=2, log_every=2, tasks=["stand"],
                          reward_set_size=100, progress=False, run_dir=str(tmp_path / "run"),
                          data_root=str(root))
        meta = Trainer(cfg).run()
        assert meta["status"] == "finished"
        returns = (tmp_path / "run" / "eval.csv").read_text().splitlines()
        assert len(returns) == 1 + 2  # header + two episodes of stand
    assert name not in registry.names()


def test_the_demo_finds_its_floor_and_old_records_their_method_rules() -> None:
    """Method facts live with the methods: the demo's floor is the grid's `floor=True` method,
    and a record written before reward_set_redraw reads as its method declared (HILP: once)."""
    from zsrl_bench.cli.demo import floor_of
    from zsrl_bench.core.plugins import declared_legacy_train, legacy_in_source
    from zsrl_bench.launch.grid import load_grid
    from zsrl_bench.records.runs import with_legacy_values

    assert floor_of(list(load_grid("demo").methods)) == "uniform"
    with pytest.raises(ValueError, match="exactly one floor"):
        floor_of(["fb", "hilp"])
    assert declared_legacy_train() == {"hilp": {"reward_set_redraw": False}}
    assert with_legacy_values({"algorithm": "hilp"})["reward_set_redraw"] is False
    assert "reward_set_redraw" not in with_legacy_values({"algorithm": "fb"})
    assert with_legacy_values({"algorithm": "hilp", "reward_set_redraw": True})[
        "reward_set_redraw"] is True  # a record that states it keeps it
    source = '@register("m", C, "d", legacy_train={"x": 1})\nclass A: ...\n'
    assert legacy_in_source(source) == {"m": {"x": 1}}


def test_a_legacy_train_that_is_no_literal_is_one_line() -> None:
    from zsrl_bench.core.errors import UserError
    from zsrl_bench.core.plugins import legacy_in_source

    assert legacy_in_source('@register("m", C, legacy_train=None)\nclass A: ...\n') == {}
    with pytest.raises(UserError, match=r"x.py: @register\('m', ...\) legacy_train= must be a "
                                        r"literal dict"):
        legacy_in_source('@register("m", C, legacy_train=VALUES)\nclass A: ...\n', "x.py")
