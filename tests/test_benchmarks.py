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
    tiny = "tiny" if "tiny" in registry.get(name).config_cls.PRESETS else None  # optional
    out = speed.bench(speed.SpeedConfig(algorithm=name, preset=tiny, batch_size=32, steps=2,
                                        warmup=1, threads=1))
    assert out["algorithm"] == name and out["updates_per_s"] > 0 and out["metrics_finite"]
    assert out["parameters"] > 0


def test_train_speed_measures_the_gemm_floor_and_the_compiled_update() -> None:
    """FB's update at batch 32: its recorded matmuls carry the FLOPs of its layers (F's first
    layer alone is 2 x 32 x (obs + action) x width, forward), they take less time alone than
    the whole update, and the compiled twin takes the same updates (tiny differences only)."""
    speed = load("train_speed")
    out = speed.bench(speed.SpeedConfig(algorithm="fb", preset="tiny", batch_size=32, steps=3,
                                        warmup=1, threads=1, compiled=True,
                                        compile_backend="aot_eager"))
    floor = out["gemm_floor"]
    assert floor["matmuls"] > 20 and floor["gflop"] > 0  # F, B, actor: forward and backward
    assert 0 < out["fraction_of_gemm_floor"] < 1.0  # nothing runs faster than its matmuls alone
    compiled = out["compiled"]
    assert compiled["updates_per_s"] > 0 and compiled["first_call_s"] > 0
    assert compiled["max_param_abs_diff_vs_eager"] < 1e-4


def test_the_matmul_recorder_counts_flops_of_known_shapes() -> None:
    import torch

    speed = load("train_speed")
    a, b, c = torch.randn(4, 3), torch.randn(3, 5), torch.randn(2, 4, 3)
    recorder = speed._MatmulRecorder()
    with recorder:
        torch.mm(a, b)
        torch.nn.functional.linear(a, b.T, torch.zeros(5))  # addmm
        torch.bmm(c, torch.randn(2, 3, 6))
    assert [name for name, _ in recorder.calls] == ["mm", "addmm", "bmm"]
    assert [speed._matmul_flops(shapes) for _, shapes in recorder.calls] == [
        2 * 4 * 3 * 5, 2 * 4 * 3 * 5, 2 * 2 * 4 * 3 * 6]


def test_gpu_check_cpu_part_runs_every_method(capsys: pytest.CaptureFixture) -> None:
    """The CPU part of the first-GPU script, CI-sized: every method's twin on the CPU matches
    exactly, and the FB evaluation and BREEZE act timings come out (compiled twins: the next
    test, for one method; every method's compiled update: tests/test_compiled_update.py)."""
    import json

    check = load("gpu_check")
    assert check.main(["device=cpu", "preset=tiny", "updates=2", "timed=2", "episodes=1",
                       "batch_size=32", "compiled=false"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(out["methods"]) == registry.learning_names()
    for name, result in out["methods"].items():
        assert result["max_param_abs_diff"] == 0.0, name
        assert all(v == 0.0 for step in result["metric_abs_diff_per_update"]
                   for v in step.values()), name
        assert result["updates_per_s"] > 0 and "compiled" not in result, name
    assert out["fb_evaluation"]["tasks"] == 4 and out["breeze_act"]["envs"] == 40


def test_gpu_check_compiled_twin(capsys: pytest.CaptureFixture) -> None:
    """The compile_update twin beside the eager one on the same device: equal generators, its
    first update (from equal weights) within float error, its speed."""
    import json

    check = load("gpu_check")
    assert check.main(["device=cpu", "preset=tiny", "updates=2", "timed=2", "episodes=1",
                       "batch_size=32", "algorithms=[td3]", "compile_backend=aot_eager"]) == 0
    compiled = json.loads(capsys.readouterr().out)["methods"]["td3"]["compiled"]
    assert compiled["backend"] == "aot_eager" and compiled["updates_per_s"] > 0
    assert compiled["generator_equal"] and compiled["first_call_s"] > 0
    assert max(compiled["metric_abs_diff_per_update"][0].values()) < 1e-4


def test_gpu_check_refuses_in_one_line_without_cuda() -> None:
    import subprocess

    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the refusal is for CPU-only machines")
    done = subprocess.run([sys.executable, str(BENCHMARKS / "gpu_check.py")],
                          capture_output=True, text=True, timeout=300)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "no CUDA device here" in lines[0]


def test_threads_benchmark_records_each_runs_thread_count(capsys: pytest.CaptureFixture) -> None:
    """CI-sized: the three cases run and each run's recorded torch_threads is the one asked."""
    import json

    threads = load("threads")
    assert threads.main(["processes=2", "steps=8", "preset=tiny"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["torch_threads"] for r in out["together_threads_1"]] == [1, 1]
    assert len(out["together_default_threads"]) == 2 and len(out["alone_default_threads"]) == 1
    assert all(r["updates_per_s"] > 0 for case in ("alone_default_threads",
                                                    "together_default_threads",
                                                    "together_threads_1") for r in out[case])
