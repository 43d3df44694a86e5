# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/platoon-slam demo --out outputs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)  # each prints a table for docs/benchmarks.md; together about an hour on 2 cores
	$(BIN)/pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/bench_simulation.py
	$(BIN)/python benchmarks/bench_panel_error.py
	$(BIN)/python benchmarks/bench_methods.py
	$(BIN)/python benchmarks/bench_long_runs.py
	$(BIN)/python benchmarks/bench_speed.py
	$(BIN)/python benchmarks/bench_g2o.py

clean:
	rm -rf $(VENV) outputs build *.egg-info
