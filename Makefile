# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH_PIN := torch==2.13.0
STAMP := $(VENV)/.installed
# Test processes (pytest-xdist): CI's 2 cores; each test uses one torch thread. `make test TEST_WORKERS=0`: in one process.
TEST_WORKERS ?= 2

.PHONY: install run test lint bench results-report clean

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# The CPU build of torch, pinned: an open range could pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet $(TORCH_PIN)
	$(BIN)/pip install --quiet -e '.[dev,ray]'
	touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/python -m vmap_cli.demo

test: install
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadscope

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: install
	$(BIN)/python bench/env_speed.py
	$(BIN)/python bench/train_speed.py --async --busy

# docs/reproduction.md and the README's across-seed tables, from the committed results/
results-report: install
	$(BIN)/python scripts/readme_results.py

clean:
	rm -rf $(VENV) build *.egg-info
