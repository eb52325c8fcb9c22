# One entry point for setting up, running and testing pbrl-gym.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
# Where torch comes from: empty is pip's configured index; on Linux, where PyPI serves the CUDA
# build, `make TORCH_INDEX=https://download.pytorch.org/whl/cpu install` takes the CPU one.
TORCH_INDEX ?=

.PHONY: install train demo test test-all lint bench

# The stamp file makes installation idempotent: it reruns only when pyproject.toml changes.
$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install -q -e '.[all]'
	touch $@

install: $(VENV)/.installed

# The main job: STAR on HalfCheetah-v5 from 100 scripted preference labels (about 6 minutes on
# 2 CPU cores); outputs in runs/star-HalfCheetah-v5-s0/. Run again, it continues a stopped run
# (or evaluates the finished one again) from its checkpoint.
MAIN_RUN := runs/star-HalfCheetah-v5-s0
train: install
	if [ -f $(MAIN_RUN)/checkpoint.pt ]; then $(BIN)/pbrl-gym train --resume $(MAIN_RUN); \
	else $(BIN)/pbrl-gym train --overwrite; fi

demo: install
	$(BIN)/pbrl-gym demo

test: install
	$(BIN)/python -m pytest -q

test-all: install
	$(BIN)/python -m pytest -q -m ''

lint: install
	$(BIN)/ruff check pbrl_gym agents tests examples benchmarks

bench: install
	$(BIN)/python benchmarks/bench_step_overhead.py
	$(BIN)/python benchmarks/bench_relabel.py
