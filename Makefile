# zsrl-bench: `make demo` and `make test` work on a fresh machine that has only python3.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# A CPU build of torch is enough here and is much smaller than the default CUDA build.
# On a GPU machine: `make setup TORCH_SPEC=torch`.
TORCH_SPEC ?= torch==2.13.0

.PHONY: setup demo test test-fast lint bench clean

$(BIN)/zsrl: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(BIN)/zsrl

setup: $(BIN)/zsrl

demo: setup
	$(BIN)/python -m zsrl_bench.cli.demo

test: setup
	$(BIN)/python -m pytest -q

# the fast tier: every test a measured run found under a second (tests/slow_tests.txt)
test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python benchmarks/data.py

clean:
	rm -rf $(VENV) .pytest_cache

# A small local dataset axis for walker: random and the four exploration collectors (URLB's
# agents, preset=cpu: docs/collectors.md), then a coverage summary (summary_vs_*.png).
DATASET_EPISODES ?= 10
COLLECT_THREADS ?= 1
.PHONY: datasets
datasets: setup
	$(BIN)/zsrl collect domain=walker policy=random episodes=$(DATASET_EPISODES)
	for policy in rnd aps proto diayn; do \
		$(BIN)/zsrl collect domain=walker policy=$$policy episodes=$(DATASET_EPISODES) \
			preset=cpu threads=$(COLLECT_THREADS) || exit 1; \
	done
	$(BIN)/zsrl dataset-summary domain=walker dataset=random compare=[rnd,aps,proto,diayn]
