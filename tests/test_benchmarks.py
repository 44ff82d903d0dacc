"""The benchmark scripts still run what they measure: `benchmarks/train_speed.py` times a few
updates of every learning method (CI-sized: tiny nets, small batches), so the script cannot
drift from the method contract."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from zsrl_bench.agents import registry

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load(name: str):
    sys.path.insert(0, str(BENCHMARKS))  # the scripts import their helper as `_script`
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", registry.learning_names())
def test_train_speed_times_every_method(name: str) -> None:
    speed = load("train_speed")
    out = speed.bench(speed.SpeedConfig(algorithm=name, preset="tiny", batch_size=32, steps=2,
                                        warmup=1, threads=1))
    assert out["algorithm"] == name and out["updates_per_s"] > 0 and out["metrics_finite"]
    assert out["parameters"] > 0
