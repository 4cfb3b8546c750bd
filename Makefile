# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH_PIN := torch==2.13.0
# Where pip looks for torch: empty, its configured index (here: the local CPU wheel); elsewhere
# `make install TORCH_INDEX=https://download.pytorch.org/whl/cpu` avoids PyPI's CUDA build.
TORCH_INDEX ?=
STAMP := $(VENV)/.installed
# Test processes (pytest-xdist): CI's 2 cores; each test uses one torch thread. `make test TEST_WORKERS=0`: in one process.
TEST_WORKERS ?= 2

.PHONY: install run test test-fast lint bench results-report clean

$(STAMP): pyproject.toml Makefile
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null || \
		{ echo "Error: PYTHON=$(PYTHON) is not Python 3.11 or newer (give one: make PYTHON=python3.12 ...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch pinned to one version: an open range could pull a newer, multi-GB CUDA build.
	$(BIN)/pip install --quiet $(TORCH_PIN) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/pip install --quiet -e '.[dev,ray]'
	touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/python -m vmap_cli.cli.demo

test: install
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadscope

# For editing: no test that trains, starts a process or starts Ray (the `slow` marker); under a minute on 2 cores.
test-fast: install
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadscope -m "not slow"

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: install
	$(BIN)/python bench/env_speed.py
	$(BIN)/python bench/train_speed.py --async --busy

# docs/reproduction.md (+ .json, figures/) from the committed results/: the docs build
results-report: install
	$(BIN)/python scripts/build_docs.py

clean:
	rm -rf $(VENV) build *.egg-info
