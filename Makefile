# dfgat: `make demo` runs the main job on the embedded synthetic dataset, `make test` runs the tests.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.dfgat-installed

.DEFAULT_GOAL := help
.PHONY: help install test test-full demo demo-train bench bench-train lint format clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "} {printf "  make %-10s %s\n", $$1, $$2}'

install: $(STAMP) ## create .venv with torch (CPU build), dfgat and its dev tools; provide libusb for Open3D

$(STAMP): pyproject.toml scripts/ensure_libusb.sh
	@bash scripts/ensure_libusb.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e '.[dev,sweeps,tensorboard,baselines,recordings]'
	$(PY) -c "import open3d, torch, lightning, hydra; print('[dfgat] installed: torch', torch.__version__, '| open3d', open3d.__version__)"
	@touch $(STAMP)

# two pytest workers, one per core, each test file on one worker (its fixtures and its order kept),
# each worker's torch and OpenMP on one thread (two workers of two threads each oversubscribe 2 cores)
TEST_WORKERS ?= 2
test: install ## the test suite (slow-marked tests excluded), minutes on a 2-core CPU
	OMP_NUM_THREADS=1 $(PY) -m pytest -m "not slow" -q -n $(TEST_WORKERS) --dist loadfile

test-full: install ## every test, the slow ones included
	$(PY) -m pytest -q

demo: install ## the main job: synthetic test drives, DFGAT (shipped weights) vs FPFH + RANSAC, report (about 5 min)
	$(VENV)/bin/dfgat-recipe recipe=demo

demo-train: install ## the demo with the backbone and the matcher trained from scratch (about 30 min on 2 cores)
	$(VENV)/bin/dfgat-recipe recipe=demo_train

bench: install ## DFGAT vs FPFH + RANSAC latency side by side (needs dfgat-synth and dfgat-pairs first)
	$(PY) bench/registration_speed.py

bench-train: install ## training steps/s of each network by phase, against 13d3e99 side by side (about 10 min; builds its data once)
	$(PY) bench/train_throughput.py --prepare --against $(or $(AGAINST),13d3e99)

lint: install ## ruff checks, and the layers of pyproject.toml's [tool.importlinter] contracts
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench
	$(VENV)/bin/lint-imports --no-cache --no-logo

format: install ## ruff fixes and formatting
	$(VENV)/bin/ruff check --fix src tests bench
	$(VENV)/bin/ruff format src tests bench

clean: ## remove caches and build files (keeps .venv, data and logs)
	rm -rf .pytest_cache .ruff_cache build dist src/*.egg-info
	find . -name __pycache__ -type d -prune -not -path './.venv/*' -exec rm -rf {} +
