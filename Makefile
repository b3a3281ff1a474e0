# InstructioNet developer commands. `make test` is the one test command (.ci/run calls it).
# Works from a clean clone (creates .venv) and with an existing .venv (only re-runs pip when
# pyproject.toml or scripts/setup_system.sh changed since the last setup).

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.stamp

# Extra pip arguments for the torch install only. This machine's pip config already supplies the local
# CPU wheel; elsewhere pass pip options that point at a CPU build, e.g. TORCH_PIP_ARGS="--index-url URL".
TORCH_PIP_ARGS ?=

# pytest-xdist workers (CI has 2 cores).
PYTEST_WORKERS ?= 2
PYTEST_ARGS    ?=

# Headless rendering everywhere (pyrender through EGL on Mesa llvmpipe).
export PYOPENGL_PLATFORM ?= egl

SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
.DELETE_ON_ERROR:

.PHONY: help setup test demo lint format typecheck bench bench-deps test-compose clean distclean

help:
	@echo "make setup      system EGL libs (if missing), .venv, pip install -e '.[dev]'"
	@echo "make test       lint + format check + mypy + pytest (the one test command)"
	@echo "make test-compose  a real docker compose run of deploy/ (root; dockerd, Prometheus; .ci/run)"
	@echo "make demo       the whole system on this machine for DEMO_MINUTES (instructionet up), then its evaluations"
	@echo "make lint       ruff check + ruff format --check"
	@echo "make format     ruff format + ruff check --fix (rewrites files)"
	@echo "make typecheck  mypy"
	@echo "make bench      every bench/*.py as python -m bench.NAME --quick"
	@echo "make bench-deps the optional bench extra (torchrl, for bench.replay's comparison)"
	@echo "make clean      caches and build outputs (keeps .venv)"
	@echo "make distclean  clean, and remove .venv"

setup: $(STAMP)

# torch goes first and pinned: the machine's local CPU wheel. An unpinned torch would pull CUDA (GBs).
$(STAMP): pyproject.toml scripts/setup_system.sh
	bash scripts/setup_system.sh
	@if [ ! -x "$(BIN)/python" ]; then \
		echo "creating $(VENV) with $(PYTHON)"; \
		$(PYTHON) -m venv "$(VENV)"; \
	fi
	"$(BIN)/pip" install $(TORCH_PIP_ARGS) torch==2.13.0
	"$(BIN)/pip" install -e '.[dev]'
	touch "$(STAMP)"

# One intra-op thread per pytest worker unless set: 2 workers x N torch threads on 2 cores only oversubscribe.
test: setup
	"$(BIN)/ruff" check .
	"$(BIN)/ruff" format --check .
	"$(BIN)/mypy"
	OMP_NUM_THREADS=$${OMP_NUM_THREADS:-1} "$(BIN)/pytest" -n $(PYTEST_WORKERS) $(PYTEST_ARGS)

# deploy/compose.yaml really up (scripts/test_compose.sh): its own dockerd, the image from host wheels,
# 1 then 2 actors, checked through Prometheus; prints the run's figures as one JSON line. Needs root.
test-compose: setup
	bash scripts/test_compose.sh

# The embedded default for a bounded time: every service as a process, then the evaluation table.
DEMO_MINUTES ?= 4
demo: setup
	"$(BIN)/instructionet" up --out runs/demo --minutes $(DEMO_MINUTES) --publish-every 10 --eval-every 2

lint: setup
	"$(BIN)/ruff" check .
	"$(BIN)/ruff" format --check .

format: setup
	"$(BIN)/ruff" format .
	"$(BIN)/ruff" check --fix .

typecheck: setup
	"$(BIN)/mypy"

# Runs every bench/NAME.py (not __init__.py, _helpers.py, or the shared common.py / scenes.py) with --quick; all run, failures reported at the end.
bench: setup
	@failed=""; found=0; \
	for f in bench/*.py; do \
		[ -e "$$f" ] || continue; \
		name="$$(basename "$$f" .py)"; \
		case "$$name" in __init__|_*|common|scenes) continue ;; esac; \
		found=1; \
		echo "== python -m bench.$$name --quick"; \
		"$(BIN)/python" -m "bench.$$name" --quick || failed="$$failed $$name"; \
	done; \
	if [ "$$found" = 0 ]; then echo "no benchmarks in bench/ yet"; fi; \
	if [ -n "$$failed" ]; then echo "FAILED benchmarks:$$failed"; exit 1; fi

# Not part of setup: `make test` needs none of it. The project's own pin keeps torch at the CPU build.
bench-deps: setup
	"$(BIN)/pip" install -e '.[dev,bench]'

clean:
	rm -rf build dist ./*.egg-info .pytest_cache .ruff_cache .mypy_cache
	find . -path "./$(VENV)" -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf "$(VENV)"
