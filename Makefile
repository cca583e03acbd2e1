# eaa — one-command set-up. `make demo` and `make test` work from a clean clone.
PYTHON ?= python3
VENV ?= .venv
# Torch is installed first and pinned here only: this spec takes the local CPU build (an unpinned torch
# pulls a multi-GB CUDA build).
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.eaa-installed
# the mypyc build of the HFO simulator core, redone when its source changes (optional: without a
# C compiler the pure-Python source runs; see eaa_cli/envs/hfo/native.py)
NATIVE := $(VENV)/.eaa-native
# the demo: Fig. 4's 4-room setting (no rubble), a teacher seed that reaches 10.0, and students
# long enough for the EAA student's own network to learn the task
DEMO_ENV ?= usar-4room-norubble
DEMO_EPISODES ?= 16000
DEMO_SEED ?= 3
DEMO_ADVISE_EPISODES ?= 3000
# Figures: `make reproduce-figures SCALE=quick JOBS=2`; scales are in pipelines/scales.toml.
SCALE ?= paper
JOBS ?= $(shell nproc 2>/dev/null || echo 1)
FIGURES := fig4 fig5 fig6 fig7

.PHONY: install test test-all test-min test-ray typecheck lint format bench demo help reproduce-figures \
	figure-4 figure-5 figure-6 figure-7

help:
	@echo "make demo | test | test-all | test-min | test-ray | typecheck | lint | format | bench | install"
	@echo "make reproduce-figures | figure-4 ... figure-7  [SCALE=paper|quick JOBS=n]"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q -e ".[dev,native]"
	@touch $(STAMP)

$(NATIVE): $(STAMP) $(wildcard eaa_cli/envs/hfo/sim*.py)
	$(BIN)/python -m eaa_cli.envs.hfo build --optional
	@touch $(NATIVE)

install: $(NATIVE)

# the type check first: a type error fails `make test` (and CI) before the suite runs
test: $(NATIVE) typecheck
	$(BIN)/pytest -q

test-all: $(NATIVE)
	$(BIN)/pytest -q -m ""

# The suite on the declared minimum versions: every dependency of pyproject.toml (and of the dev
# extra) pinned to its floor, in a venv of its own. Torch is the Makefile's TORCH_SPEC, which is
# also torch's floor (the oldest CPU build we can install).
MIN_VENV ?= .venv-min
test-min:
	$(PYTHON) -m venv $(MIN_VENV)
	$(MIN_VENV)/bin/pip install -q --upgrade pip packaging
	$(MIN_VENV)/bin/pip install -q "$(TORCH_SPEC)"
	$(MIN_VENV)/bin/python .ci/min_constraints.py dev > $(MIN_VENV)/constraints.txt
	$(MIN_VENV)/bin/pip install -q -c $(MIN_VENV)/constraints.txt -e ".[dev]"
	$(MIN_VENV)/bin/python .ci/min_constraints.py --check
	$(MIN_VENV)/bin/pytest -q -p no:cacheprovider

# The Ray executor on a local Ray instance: a tiny sweep built with Ray gives the ids and bytes the
# local pool gives (tests named *ray*). Skips, saying so, only when Ray cannot be installed here.
test-ray: $(NATIVE)
	@if $(BIN)/pip install -q -e ".[ray]"; then \
		$(BIN)/pytest -q -m "" -k ray tests/test_sweep.py tests/test_ltt.py; \
	else echo "test-ray: skipped, Ray cannot be installed on this machine"; fi

# mypy, strict, over eaa_cli (the configuration is [tool.mypy] in pyproject.toml)
typecheck: $(STAMP)
	$(BIN)/mypy

lint: $(STAMP)
	$(BIN)/ruff check eaa_cli tests benchmarks
	$(BIN)/ruff format --check eaa_cli tests benchmarks

format: $(STAMP)
	$(BIN)/ruff format eaa_cli tests benchmarks
	$(BIN)/ruff check --fix eaa_cli tests benchmarks

bench: $(NATIVE)
	$(BIN)/python benchmarks/bench_usar.py
	$(BIN)/python benchmarks/bench_distill.py
	$(BIN)/python benchmarks/bench_hfo.py

demo: $(NATIVE)
	$(BIN)/eaa train-teacher --env $(DEMO_ENV) --episodes $(DEMO_EPISODES) --seed $(DEMO_SEED) --name demo-teacher
	$(BIN)/eaa evaluate demo-teacher --env $(DEMO_ENV) --episodes 300
	@$(BIN)/eaa evaluate demo-teacher --env $(DEMO_ENV) --episodes 300 --json | $(BIN)/python -c \
		"import json, sys; m = json.load(sys.stdin)['mean_return']; print(f'demo teacher: greedy mean {m:.2f} over 300 episodes: ' + ('reached 9.5' if m >= 9.5 else 'BELOW 9.5: the advised runs below learn from a weaker teacher'))"
	$(BIN)/eaa distill --teacher demo-teacher --seed 0 --name demo-tree
	$(BIN)/eaa trees show demo-tree --agent medic
	$(BIN)/eaa advise --teacher demo-teacher --tree demo-tree --heuristic mistake --method eaa \
		--episodes $(DEMO_ADVISE_EPISODES) --budget 2000 --seed 0 --name demo-advise
	$(BIN)/eaa advise --teacher demo-teacher --heuristic mistake --method aa \
		--episodes $(DEMO_ADVISE_EPISODES) --budget 2000 --seed 0 --name demo-advise-aa
	$(BIN)/eaa logs summary demo-advise
	$(BIN)/eaa plot curves demo-advise demo-advise-aa --out demo-curves.png \
		--title "$(DEMO_ENV), mistake correcting: EAA vs AA (budget 2000)"

# Every figure: build the missing cells of all pipelines in one sweep (shared cells once), then
# draw each figure from the store into artifacts/figures/<fig>-<scale>.{png,pdf,csv}.
reproduce-figures: $(NATIVE)
	$(BIN)/eaa sweep $(FIGURES) --scale $(SCALE) --jobs $(JOBS)
	for fig in $(FIGURES); do $(BIN)/eaa plot $$fig --scale $(SCALE) --out artifacts/figures || exit 1; done

figure-4 figure-5 figure-6 figure-7: figure-%: $(NATIVE)
	$(BIN)/eaa sweep fig$* --scale $(SCALE) --jobs $(JOBS)
	$(BIN)/eaa plot fig$* --scale $(SCALE) --out artifacts/figures
