# Quick start: `make demo` then `make test`. Both run `make setup` (idempotent) first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH_VERSION ?= 2.13.0
# The package admits mujoco>=3.4,<4.2 (pyproject.toml); setup installs 3.11.x so that the
# gymnasium-robotics comparison (bench, eval/oracle_on_gym_robotics.py) keeps running: gymnasium-robotics
# 1.4.2 breaks on mujoco >= 3.12. Another version: `make setup MUJOCO_SPEC='mujoco==4.1.*'` in a fresh venv.
MUJOCO_SPEC ?= mujoco==3.11.*
export MUJOCO_GL ?= egl
export LP_NUM_THREADS ?= 0
PYTEST_ARGS ?=

.PHONY: setup demo test lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# torch is pinned and installed first: on these machines `pip install torch==2.13.0` takes the CPU
# build that lies on disk; on a GPU machine the same line takes PyPI's CUDA build.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet torch==$(TORCH_VERSION)
	$(BIN)/python -m pip install --quiet -e '.[dev,ray,onnx]' '$(MUJOCO_SPEC)'
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/robo-asym demo --out runs/demo

test: setup
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/robo-asym bench env --task push --json eval/results/bench_env.json

clean:
	rm -rf runs .pytest_cache
