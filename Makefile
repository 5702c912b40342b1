# Two commands for a fresh machine:  `make run` (the main job)  and  `make test` (the test suite).
# Both create and reuse .venv; PyTorch is pinned to 2.13.0, installed before the project.
# Its CPU build comes from pip's configured sources (the project's machines hold it locally); where
# PyPI would give the multi-GB CUDA build instead (plain Linux), take it from PyTorch's CPU index:
#   make test TORCH_INDEX=https://download.pytorch.org/whl/cpu
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TORCH  ?= torch==2.13.0
TORCH_INDEX ?=
ARGS   ?=
# the tests in parallel processes (pytest-xdist), one per core up to 4; TEST_ARGS= runs them in one
TEST_ARGS ?= -n auto --maxprocesses=4 --dist worksteal

.PHONY: run test lint bench venv clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(PY) -m ras_torchrl $(ARGS)

test: $(STAMP)
	$(PY) -m pytest $(TEST_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) outputs multirun
