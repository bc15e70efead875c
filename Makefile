# growbw: every target bootstraps its own virtual environment from python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SEED   ?= 1
ARGS   ?=

.PHONY: setup test lint learn paper matrix check-matrix nightly localization bench clean help

help:
	@echo "make setup                         create .venv with growbw installed"
	@echo "make learn [LOG=run.mcap MAP=map.yaml OUT=dir]   learn a log (no LOG: simulate the example)"
	@echo "make test                          run the tests"
	@echo "make lint                          import layers, ruff and mypy"
	@echo "make paper                         the paper's Table 1 on the koenig96 example"
	@echo "make matrix                        every example x sensor x container, simulated and learned"
	@echo "make check-matrix                  example maps broken on purpose: does growbw check find the errors?"
	@echo "make nightly FLEET=dir SITE=name   the fleet batch"
	@echo "make localization                  how the learned model helps localisation (held-out logs)"
	@echo "make bench                         speed and memory against their targets (data/derived/bench.json)"

$(STAMP): pyproject.toml requirements.lock
	@echo "make: installing growbw and its pinned dependencies into $(VENV)/ (about a minute, once)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c requirements.lock -e '.[test,lint]'
	@echo "make: $(VENV)/ is ready ($(BIN)/growbw)"
	@touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

lint: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/ruff check .
	$(BIN)/mypy pipeline stages

ifdef LOG
OUT ?= data/derived/runs/$(notdir $(basename $(patsubst %/,%,$(LOG))))
learn: $(STAMP)
	$(BIN)/growbw learn $(LOG) $(if $(MAP),--map $(MAP)) --out $(OUT) $(ARGS)
else
MAP   ?= examples/hospital/map.yaml
TRUTH ?= $(dir $(MAP))truth.csv
EXAMPLE := $(notdir $(patsubst %/,%,$(dir $(MAP))))
OUT ?= data/derived/runs/$(EXAMPLE)-example
learn: $(STAMP)
	$(BIN)/growbw simulate --map $(MAP) --truth $(TRUTH) --out $(OUT)/$(EXAMPLE).mcap --seed $(SEED) --coverage 2
	$(BIN)/growbw learn $(OUT)/$(EXAMPLE).mcap --map $(MAP) --out $(OUT) $(ARGS)
	$(BIN)/growbw evaluate $(OUT) --truth $(TRUTH)
endif

paper: $(STAMP)
	$(BIN)/python -m stages.experiments.paper $(ARGS)

matrix: $(STAMP)
	$(BIN)/python -m stages.experiments.matrix $(ARGS)

check-matrix: $(STAMP)
	$(BIN)/python -m stages.experiments.check_matrix $(ARGS)

nightly: $(STAMP)
	@test -n "$(FLEET)" || { echo "make nightly needs FLEET=dir (and SITE=name)"; exit 2; }
	$(BIN)/growbw nightly $(FLEET) --site $(or $(SITE),site) $(ARGS)

localization: $(STAMP)
	$(BIN)/python -m stages.experiments.localization $(ARGS)

BENCH_STAMP := $(VENV)/.bench-stamp
$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c requirements.lock -e '.[bench]'
	@touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/python -m stages.bench --json data/derived/bench.json $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache
