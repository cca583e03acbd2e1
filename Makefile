# eaa — one-command set-up. `make demo` and `make test` work from a clean clone.
PYTHON ?= python3
VENV ?= .venv
# Torch is installed first and pinned here only: this spec takes the local CPU build (an unpinned torch
# pulls a multi-GB CUDA build).
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.eaa-installed
DEMO_EPISODES ?= 16000
DEMO_SEED ?= 2
DEMO_ADVISE_EPISODES ?= 500

.PHONY: install test test-all lint format bench demo help

help:
	@echo "make demo | test | test-all | lint | format | bench | install"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/pytest -q

test-all: $(STAMP)
	$(BIN)/pytest -q -m ""

lint: $(STAMP)
	$(BIN)/ruff check eaa_cli tests benchmarks
	$(BIN)/ruff format --check eaa_cli tests benchmarks

format: $(STAMP)
	$(BIN)/ruff format eaa_cli tests benchmarks
	$(BIN)/ruff check --fix eaa_cli tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_usar.py
	$(BIN)/python benchmarks/bench_distill.py

demo: $(STAMP)
	$(BIN)/eaa train-teacher --env usar-4room --episodes $(DEMO_EPISODES) --seed $(DEMO_SEED) --name demo-teacher
	$(BIN)/eaa evaluate demo-teacher --env usar-4room --episodes 300
	$(BIN)/eaa distill --teacher demo-teacher --seed 0 --name demo-tree
	$(BIN)/eaa trees show demo-tree --agent medic
	$(BIN)/eaa advise --teacher demo-teacher --tree demo-tree --heuristic mistake --method eaa \
		--episodes $(DEMO_ADVISE_EPISODES) --budget 2000 --seed 0 --name demo-advise
	$(BIN)/eaa advise --teacher demo-teacher --tree demo-tree --heuristic mistake --method aa \
		--episodes $(DEMO_ADVISE_EPISODES) --budget 2000 --seed 0 --name demo-advise-aa
	$(BIN)/eaa logs summary demo-advise
	$(BIN)/eaa plot curves demo-advise demo-advise-aa --out demo-curves.png \
		--title "usar-4room, mistake correcting: EAA vs AA (budget 2000)"
