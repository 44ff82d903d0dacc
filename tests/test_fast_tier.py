"""The fast tier: tests/slow_tests.txt names real tests, and scripts/slow_tests.py rewrites it
from a durations log."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG = """============================= slowest durations ==============================
3.50s call     tests/test_grid.py::test_a
0.40s setup    tests/test_grid.py::test_b[fb]
0.70s call     tests/test_grid.py::test_b[fb]
0.20s call     tests/test_grid.py::test_c
"""


def test_the_list_names_tests_that_exist() -> None:
    listed = [line for line in (ROOT / "tests" / "slow_tests.txt").read_text().splitlines()
              if line and not line.startswith("#")]
    assert listed == sorted(listed) and len(listed) > 10
    for node in listed:
        path, _, name = node.partition("::")
        source = (ROOT / path).read_text()
        assert f"def {name.split('[')[0]}(" in source, node


def test_the_script_lists_what_took_over_the_bound(tmp_path: Path) -> None:
    log, out = tmp_path / "durations.log", tmp_path / "slow.txt"
    log.write_text(LOG)
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "slow_tests.py"), str(log),
                           "--over", "1.0", "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "2 of 3 tests over 1 s" in done.stdout
    lines = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert lines == ["tests/test_grid.py::test_a", "tests/test_grid.py::test_b[fb]"]
    log.write_text("no durations here\n")
    refused = subprocess.run([sys.executable, str(ROOT / "scripts" / "slow_tests.py"), str(log),
                              "--out", str(out)], capture_output=True, text=True)
    assert refused.returncode == 2 and "no durations in it" in refused.stderr
