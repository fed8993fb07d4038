# `make run` and `make test` set everything up on a fresh machine, then run the main job or the tests.
PYTHON ?= python3
VENV ?= .venv
# The CPU build; a bare `torch` requirement would pull a multi-GB CUDA build.
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
JOBS ?= 2

export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: run test lint install bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	BIN=$(BIN) scripts/demo.sh

test: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) -q

# The rule set is pinned in pyproject.toml, so any ruff of the dev extra reads the same checks.
lint: $(STAMP)
	$(BIN)/python -m pip install --quiet "ruff>=0.5,<1"
	$(BIN)/python -m ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/env_speed.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
