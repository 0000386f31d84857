# fjr: two commands on a fresh machine.
#   make run    set up the virtual environment and run the main job on built-in defaults
#   make test   set up the virtual environment and run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: all setup run sim lint test test-vcan mutate bench reliability soak tune compare compare-figures reproduce clean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/fjr-hil --case 1 --out runs/hil-case1

sim: $(STAMP)
	$(BIN)/fjr-sim --case 1 --out runs/case1

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest -q

# one module: make mutate MUTATE="--only plant" (tools/mutate.py --help)
mutate: $(STAMP)
	nice -n 10 $(BIN)/python tools/mutate.py --out runs/mutate $(MUTATE)

test-vcan: $(STAMP)
	tools/vcan/test_vcan.sh

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

reliability: $(STAMP)
	$(BIN)/python -m fjr_rt.reliability --out runs/reliability

soak: $(STAMP)
	$(BIN)/python -m fjr_rt.reliability --soak-only --soak 600 --out runs/soak

tune: $(STAMP)
	$(BIN)/fjr-tune --algo both --trials 20 --seed 1 --out runs/tune

compare: $(STAMP)
	$(BIN)/fjr-compare --montecarlo --out runs/compare

# regenerate the committed comparison figures and tables (README, docs/compare.md)
compare-figures: $(STAMP)
	$(BIN)/fjr-compare --montecarlo --out docs/figures/compare

reproduce: $(STAMP)
	$(BIN)/python scripts/reproduce.py

clean:
	rm -rf $(VENV) runs build *.egg-info
