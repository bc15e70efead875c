# growbw: every target bootstraps its own virtual environment from python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
MAP    ?= examples/koenig96/map.yaml
TRUTH  ?= $(dir $(MAP))truth.csv
SEED   ?= 1
ARGS   ?=

.PHONY: setup test learn paper bench clean help

help:
	@echo "make setup                         create .venv with growbw installed"
	@echo "make learn [LOG=run.mcap MAP=map.yaml OUT=dir]   learn a log (no LOG: simulate the example)"
	@echo "make test                          run the tests"
	@echo "make paper                         the paper's Table 1 on the koenig96 example"

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c requirements.lock -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

ifdef LOG
OUT ?= data/derived/runs/$(notdir $(basename $(patsubst %/,%,$(LOG))))
learn: $(STAMP)
	$(BIN)/growbw learn $(LOG) --map $(MAP) --out $(OUT) $(ARGS)
else
OUT ?= data/derived/runs/$(notdir $(patsubst %/,%,$(dir $(MAP))))-example
learn: $(STAMP)
	$(BIN)/growbw sample --map $(MAP) --truth $(TRUTH) --out $(OUT)/reports.parquet --seed $(SEED)
	$(BIN)/growbw learn $(OUT)/reports.parquet --map $(MAP) --out $(OUT) $(ARGS)
	$(BIN)/growbw evaluate $(OUT) --truth $(TRUTH)
endif

paper: $(STAMP)
	$(BIN)/python -m stages.paper $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache
