# make venv | make test | make sim   (each creates .venv from pinned requirements when missing)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test sim scenes bench-node study study-quick bench bench-breakdown bench-deps clean clean-cache

venv: $(STAMP)

# the project itself goes in editable, so `python -m atom_previz` and `import atom_previz` work from any folder
$(STAMP): requirements.txt requirements-nodeps.txt constraints.txt setup.py Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	$(PY) -m pip install -q --no-deps -r requirements-nodeps.txt
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m atom_previz warmup
	touch $(STAMP)

# lint first (ruff.toml), then the tests on both cores (pytest-xdist: two workers, each test file on one)
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -n 2 --dist loadfile

# the ROS 2 node on the default scene (config/sim.yaml); extra flags: make sim ARGS="--rtf 0.5"
sim: $(STAMP)
	$(PY) -m atom_previz sim paper_4_6_nonrigid_strings $(ARGS)

scenes: $(STAMP)
	$(PY) -m atom_previz scenes

# node figures: achieved real-time factor at 1k/10k/100k atoms, message build times
bench-node: $(STAMP)
	$(PY) scripts/bench_node.py
# speed against accuracy: the full study writes docs/study/ (~15 min on 2 shared cores)
study: $(STAMP)
	$(PY) -m atom_previz study --out docs/study

study-quick: $(STAMP)
	$(PY) -m atom_previz study --quick --out build/study-quick

# engine and LAMMPS (if installed: make bench-deps) on the same scenes, in one run
bench: $(STAMP)
	$(PY) -m atom_previz bench --json --chart docs/perf_scaling.png > docs/bench.json.new
	mv docs/bench.json.new docs/bench.json
	$(PY) -m atom_previz.bench.table docs/bench.json README.md

BENCH_STAMP := $(VENV)/.bench-installed
# where the time goes (docs/performance.md); --startup also times sim's cold start (empties numba's cache)
bench-breakdown: $(STAMP)
	$(PY) scripts/bench_breakdown.py $(ARGS)

bench-deps: $(BENCH_STAMP)

$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $(BENCH_STAMP)

# compile and cache the kernels a run or sim needs (make venv does it once): a quick first start
.PHONY: warmup bench-load
warmup: $(STAMP)
	$(PY) -m atom_previz warmup

# scene load time (YAML and npz, 10^3..10^6 atoms), cold and warm start; chart in docs/
bench-load: $(STAMP)
	$(PY) scripts/bench_load.py $(ARGS)

# numba's on-disk cache misses changes in callees from other modules: clear it after such edits
clean-cache:
	find atom_previz -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) build install log .pytest_cache

# controllers: train the pusher MLP (CMA-ES), measure it, run the demo over DDS
train: $(STAMP)
	$(PY) -m atom_previz train --generations 150 --seed 0 --seeds-per-eval 6

bench-control: $(STAMP)
	$(PY) scripts/bench_control.py

demo: $(STAMP)
	rm -rf out/demo_bag && mkdir -p out
	$(PY) -m atom_previz demo --record out/demo_bag

# recording figures: steps/s with and without recording, bytes per simulated second
.PHONY: bench-record pictures
bench-record: $(STAMP)
	$(PY) scripts/bench_record.py

# the pictures in docs/: recorded headless into out/pictures, rendered from the bags
PICS := out/pictures
pictures: $(STAMP)
	rm -rf $(PICS) && mkdir -p $(PICS)
	$(PY) -m atom_previz run paper_4_6_nonrigid_strings --record $(PICS)/strings_4_6 > /dev/null
	$(PY) -m atom_previz render $(PICS)/strings_4_6 -o docs/figure18_nonrigid_strings.png --view iso \
		--at 0,400,800,1200,1600,2000,2800,4000
	$(PY) -m atom_previz render $(PICS)/strings_4_6 --gif --view iso --frames 60 -o docs/figure18_nonrigid_strings.gif
	$(PY) -m atom_previz run paper_4_1_bond --record $(PICS)/bond_4_1 --record-rate 100 > /dev/null
	$(PY) -m atom_previz render $(PICS)/bond_4_1 --plot y -o docs/figure2_bond_y.png
	$(PY) -m atom_previz render paper_4_5_strings_rigid --plot x -o docs/figure15_rigid_strings_x.png
	$(PY) -m atom_previz render paper_4_2_string_2bonds --view iso --at 0,100,200,300,400,500,700,870 \
		-o docs/figure5_string_2bonds.png
	$(PY) -m atom_previz run drop_and_settle --record $(PICS)/drop_and_settle > /dev/null
	$(PY) -m atom_previz render $(PICS)/drop_and_settle -o docs/drop_and_settle.png --view xz \
		--at 0,60,120,180,260,400,700,1500
	$(PY) -m atom_previz render $(PICS)/drop_and_settle --gif --view iso --frames 45 -o docs/drop_and_settle.gif
	$(PY) -m atom_previz run rope_over_pole --record $(PICS)/rope_over_pole > /dev/null
	$(PY) -m atom_previz render $(PICS)/rope_over_pole -o docs/rope_over_pole.png --view xz \
		--at 0,60,120,180,250,350,500,1000
	$(PY) -m atom_previz render $(PICS)/rope_over_pole --gif --view xz --frames 50 -o docs/rope_over_pole.gif
	$(PY) -m atom_previz run gripper_lift --controller gripper_lift --record $(PICS)/gripper_lift > /dev/null
	$(PY) -m atom_previz render $(PICS)/gripper_lift -o docs/gripper_lift.png --view xz \
		--at 0,150,250,300,450,800 --columns 3
	$(PY) -m atom_previz render $(PICS)/gripper_lift --gif --view iso --frames 40 -o docs/gripper_lift.gif
	$(PY) -m atom_previz run double_pendulum --steps 8000 --record $(PICS)/double_pendulum > /dev/null
	$(PY) -m atom_previz render $(PICS)/double_pendulum -o docs/double_pendulum.png --view yz \
		--at 0,1000,2000,3000,4000,5000,6000,8000
	$(PY) -m atom_previz run ur5_poke --controller ur5_poke --record $(PICS)/ur5_poke > /dev/null
	$(PY) -m atom_previz render $(PICS)/ur5_poke -o docs/ur5_poke.png --view xz --at 0,400,700,900,1100,1400,1800 \
		--columns 4
	$(PY) -m atom_previz render $(PICS)/ur5_poke --gif --view iso --frames 40 -o docs/ur5_poke.gif

# robots: the pendulum against rigid-body theory, holding and reaching, link bending (docs/robots.md)
.PHONY: robots
robots: $(STAMP)
	$(PY) scripts/robot_pendulum.py --bond-reach 3
	$(PY) scripts/robot_pendulum.py --bond-reach 3 --tau 0.001 --dt 0.001
	$(PY) scripts/robot_hold.py --tau 0.005 --gravity 0.5
	$(PY) scripts/robot_hold.py --robot panda --tau 0.005 --gravity 0.5
	$(PY) scripts/robot_hold.py --tau 0.01 --gravity 9.81
	$(PY) scripts/robot_hold.py --chart docs/robot_bending.png

# reliability: heavy checks (command flood, stalled subscriber) and the 10-minute soak
.PHONY: reliability soak
reliability: $(STAMP)
	$(PY) -m pytest -s test/reliability/heavy_load.py

soak: $(STAMP)
	$(PY) scripts/soak.py --duration 600
