# Quick start: `make report` runs the paper's case study, `make test` runs the tests (the docs
# build included), `make docs` builds the documentation.
# Each target creates the virtual environment .venv from pyproject.toml on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= reports/paper

.PHONY: test report docs bench clean-venv

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

# the tests in a worker per core (pytest-xdist), each test file in one worker
test: $(BIN)/.installed
	$(BIN)/python -m pytest -q -n auto --dist loadfile

report: $(BIN)/.installed
	$(BIN)/pemvbi modes --case paper --out $(OUT)
	$(BIN)/pemvbi deterministic --case paper --out $(OUT)
	$(BIN)/pemvbi report --case paper --speeds 250 300 350 --samples 100 --seed 1 --jobs 2 --out $(OUT)

docs: $(BIN)/.installed
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

bench: $(BIN)/.installed
	$(BIN)/python benchmarks/bench_deterministic.py
	$(BIN)/python benchmarks/bench_pem.py
	$(BIN)/python benchmarks/bench_mc.py
	$(BIN)/python benchmarks/bench_report.py

clean-venv:
	rm -rf $(VENV)
