# make venv | make test | make sim   (each creates .venv from pinned requirements when missing)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test sim scenes bench-engine study study-quick clean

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

# speed against accuracy (issue 5): the full study writes docs/study/ (~15 min on 2 shared cores)
study: $(STAMP)
	$(PY) -m atom_previz study --out docs/study

study-quick: $(STAMP)
	$(PY) -m atom_previz study --quick --out build/study-quick

clean:
	rm -rf $(VENV) build install log .pytest_cache
