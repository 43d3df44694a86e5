# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install bench bench-real bench-long bench-doc golden clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/platoon-slam demo --out outputs/demo

test: $(STAMP)  # the code gates first (ruff: lint and format; the layer contract; mypy), then the tests, one process per core
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/lint-imports
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

bench: $(STAMP)  # each writes benchmarks/results/NAME.json (then make bench-doc); together about three hours on 2 cores
	$(BIN)/pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/bench_simulation.py
	$(BIN)/python benchmarks/bench_compression.py
	$(BIN)/python benchmarks/bench_panel_error.py
	$(BIN)/python benchmarks/bench_methods.py
	$(BIN)/python benchmarks/bench_methods.py --profile configs/paper.yaml --mapping configs/paper-mapping.yaml \
		--worlds hallway "lava tube 32 m" --methods platoon platoon-icp "graph 3-DoF" "graph 6-DoF" --no-peers \
		--name methods_paper
	$(BIN)/python benchmarks/bench_long_runs.py
	$(BIN)/python benchmarks/bench_speed.py
	$(BIN)/python benchmarks/bench_g2o.py
	$(BIN)/python benchmarks/bench_faults.py
	$(BIN)/python benchmarks/bench_faults.py --mix others
	$(BIN)/python benchmarks/bench_experiments.py

bench-real: $(STAMP)  # the real data sets in ../shared/data (docs/real-data.md); about two hours; bench_viewer.py MAP_DIR by hand
	$(BIN)/python benchmarks/bench_carmen.py
	$(BIN)/python benchmarks/bench_urg.py
	$(BIN)/python benchmarks/bench_mrclam.py
	$(BIN)/python benchmarks/bench_hannover.py

bench-long: $(STAMP)  # the 2 km soak and the online form on 1 km; about half an hour
	$(BIN)/python benchmarks/bench_soak.py
	$(BIN)/python benchmarks/bench_online.py

bench-doc: $(STAMP)  # docs/benchmarks.md from benchmarks/results/*.json
	$(BIN)/python benchmarks/render_doc.py

golden: $(STAMP)  # every output of every mode against benchmarks/golden.sha256, byte for byte; about 20 min
	$(BIN)/python benchmarks/golden.py

clean:
	rm -rf $(VENV) outputs build *.egg-info
