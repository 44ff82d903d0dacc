"""The launcher's memory estimate: sized from the dataset's files, printed by dry runs, and a
default worker count the machine cannot hold is refused (an explicit one is not)."""

from __future__ import annotations

from pathlib import Path

import pytest

from zsrl_bench import cli
from zsrl_bench.cli.grid_commands import GridConfig
from zsrl_bench.core.errors import UserError
from zsrl_bench.launch import memory
from zsrl_bench.launch.grid import cells, load_grid
from zsrl_bench.launch.launcher import check_memory

GRID = """
name: mem
methods: [fb, breeze]
domains: [quadruped]
datasets: [rnd]
seeds: [0, 1, 2, 3]
source: exorl
"""


@pytest.fixture
def fake_dataset(tmp_path: Path) -> Path:
    """An ExORL-named quadruped buffer of 5000 episodes (names only: the estimate reads no
    array)."""
    buffer = tmp_path / "data" / "exorl" / "quadruped" / "rnd" / "buffer"
    buffer.mkdir(parents=True)
    for e in range(5000):
        (buffer / f"20220101T000000_{e}_1000.npz").touch()
    (tmp_path / "mem.yaml").write_text(GRID)
    return tmp_path


def grid_cells(root: Path):
    return cells(load_grid(str(root / "mem.yaml")), str(root / "results"), str(root / "data"))


def test_estimate_is_sized_on_the_dataset_files(fake_dataset: Path) -> None:
    found = memory.estimate(grid_cells(fake_dataset))
    rows, row_bytes = 5000 * 1001, 4 * (78 + 12)
    assert found.largest == "exorl/quadruped/rnd"
    assert found.shared_gib == pytest.approx(rows * (row_bytes + 16) / memory.GIB)
    per_worker = memory.process_gib("breeze") + rows * row_bytes / memory.GIB
    assert found.per_worker_gib == pytest.approx(per_worker)
    assert found.need_gib(2) == pytest.approx(found.shared_gib + 2 * per_worker)


def test_too_many_default_workers_are_refused(fake_dataset: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    grid = grid_cells(fake_dataset)
    found = memory.estimate(grid)
    fits_one = found.shared_gib + 1.5 * found.per_worker_gib
    monkeypatch.setattr(memory, "available_gib", lambda: fits_one)
    monkeypatch.setattr("os.cpu_count", lambda: 4)
    with pytest.raises(UserError, match=r"memory estimate for 4 worker\(s\).*pass workers=1"):
        check_memory(grid, GridConfig(grid=str(fake_dataset / "mem.yaml")))
    check_memory(grid, GridConfig(grid=str(fake_dataset / "mem.yaml"), workers=4))  # explicit


def test_dry_run_prints_the_estimate(fake_dataset: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["grid", f"grid={fake_dataset / 'mem.yaml'}", "dry_run=true", "workers=2",
                     f"data_root={fake_dataset / 'data'}"]) == 0
    err = capsys.readouterr().err
    assert "memory estimate for 2 worker(s)" in err and "exorl/quadruped/rnd, shared" in err


def test_no_estimate_without_data(tmp_path: Path) -> None:
    (tmp_path / "mem.yaml").write_text(GRID)
    assert memory.estimate(grid_cells(tmp_path)) is None


def cuda_grid(root: Path) -> None:
    (root / "mem.yaml").write_text(GRID + "train:\n  device: cuda\n")


def test_gpu_estimate_counts_a_dataset_copy_per_cell(fake_dataset: Path) -> None:
    """On a GPU nothing is shared: each cell holds its dataset, its tensors and a CUDA
    context, so cells_per_gpu=3 needs three times one cell."""
    assert memory.gpu_estimate(grid_cells(fake_dataset), 2, gpu_gib=80.0) is None  # CPU cells
    cuda_grid(fake_dataset)
    found = memory.gpu_estimate(grid_cells(fake_dataset), 3, gpu_gib=80.0)
    rows, row_bytes = 5000 * 1001, 4 * (78 + 12)
    assert found.dataset_gib == pytest.approx(rows * (row_bytes + 16) / memory.GIB)
    assert found.tensors_gib == pytest.approx(memory.process_gib("breeze")
                                              - memory.PROCESS_BASE_GIB)
    assert found.need_gib() == pytest.approx(3 * (found.dataset_gib + found.tensors_gib
                                                  + memory.CUDA_CONTEXT_GIB))
    assert found.fits() and not memory.gpu_estimate(grid_cells(fake_dataset), 40,
                                                    gpu_gib=80.0).fits()


def test_more_cells_per_gpu_than_fit_are_refused_and_the_dry_run_shows_the_gpu_line(
        fake_dataset: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture) -> None:
    cuda_grid(fake_dataset)
    monkeypatch.setattr(memory, "gpu_total_gib", lambda: 10.0)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0")
    one = memory.gpu_estimate(grid_cells(fake_dataset), 1).per_cell_gib
    fit = int(10.0 // one)
    with pytest.raises(UserError, match=rf"GPU memory estimate: 8 cell\(s\) per GPU.*of 10.0 "
                                        rf"GiB: more than one GPU holds; pass cells_per_gpu={fit}"):
        check_memory(grid_cells(fake_dataset), GridConfig(grid=str(fake_dataset / "mem.yaml"),
                                                          cells_per_gpu=8))
    assert cli.main(["grid", f"grid={fake_dataset / 'mem.yaml'}", "dry_run=true",
                     "cells_per_gpu=2", f"data_root={fake_dataset / 'data'}"]) == 0
    err = capsys.readouterr().err
    assert "GPU memory estimate: 2 cell(s) per GPU" in err
    assert "GPU slots: GPU 0 <- worker 0, 1" in err


def test_each_method_states_its_own_cost() -> None:
    """The estimate reads each method's MEMORY; one that states none gets the largest stated."""
    from zsrl_bench.agents import registry

    stated = {n: registry.get(n).config_cls.MEMORY.process_gib for n in registry.names()}
    assert memory.process_gib("breeze") == stated["breeze"] == max(v for v in stated.values() if v)
    assert memory.process_gib("td3") == stated["td3"] < memory.process_gib("breeze")
    assert memory.process_gib("no_such_method") == memory.process_gib("breeze")
    assert memory.copies_observations("breeze") and not memory.copies_observations("fb")
