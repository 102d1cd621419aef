# make venv | make test | make sim   (each creates .venv from pinned requirements when missing)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test sim scenes bench-engine bench-node clean

venv: $(STAMP)

$(STAMP): requirements.txt constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

# the ROS 2 node on the default scene (config/sim.yaml); extra flags: make sim ARGS="--rtf 0.5"
sim: $(STAMP)
	$(PY) -m atom_previz sim paper_4_6_nonrigid_strings $(ARGS)

scenes: $(STAMP)
	$(PY) -m atom_previz scenes

# engine figures for the paper's scenes (issue 2); heavier benchmarks live in bench targets
bench-engine: $(STAMP)
	$(PY) scripts/bench_engine.py

# node figures (issue 3): achieved real-time factor at 1k/10k/100k atoms, message build times
bench-node: $(STAMP)
	$(PY) scripts/bench_node.py

clean:
	rm -rf $(VENV) build install log .pytest_cache
