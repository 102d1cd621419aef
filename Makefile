# make venv | make test | make sim   (each creates .venv from pinned requirements when missing)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test sim scenes bench-engine bench bench-deps clean clean-cache

venv: $(STAMP)

$(STAMP): requirements.txt constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

sim: $(STAMP)
	$(PY) -m atom_previz run paper_4_6_nonrigid_strings

scenes: $(STAMP)
	$(PY) -m atom_previz scenes

# engine figures for the paper's scenes (issue 2); heavier benchmarks live in bench targets
bench-engine: $(STAMP)
	$(PY) scripts/bench_engine.py

# issue 6: engine and LAMMPS (if installed: make bench-deps) on the same scenes, in one run
bench: $(STAMP)
	$(PY) -m atom_previz bench --chart docs/perf_scaling.png

BENCH_STAMP := $(VENV)/.bench-installed
bench-deps: $(BENCH_STAMP)

$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $(BENCH_STAMP)

# numba's on-disk cache misses changes in callees from other modules: clear it after such edits
clean-cache:
	find atom_previz -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) build install log .pytest_cache
