# adbsmc_ros: the two commands are `make run` and `make test`.
# Each creates .venv from a Python 3.12 interpreter when it is missing and installs the pinned
# dependencies (requirements.txt, versions from constraints.txt) and this package (editable).

VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
# franka-sim (the libfranka-protocol FR3 peer of the fci_bridge tests) pins other mujoco/numpy
# versions: its own venv, with the offline FR3 model built into it (tools/franka_sim_server.py).
FSIM_VENV  := .venv-franka-sim
FSIM_STAMP := $(FSIM_VENV)/.installed
PYTEST_ARGS ?=
# make test runs the suite on this many pytest-xdist workers (--dist loadgroup: a test file, and the
# franka-sim tests, each stay on one worker: conftest.py); PYTEST_WORKERS=0 runs it serially in one process (docs/testing.md)
PYTEST_WORKERS ?= 2
PYTEST_XDIST := $(if $(filter-out 0,$(PYTEST_WORKERS)),-n $(PYTEST_WORKERS) --dist loadgroup,-p no:xdist)
RUN_ARGS ?=

.PHONY: run test venv franka-sim bench soak lint clean paper compare rt-tests viz-deps mutants flaky

# The main job: bridge + ADBSMC controller + injector + recorder over ROS 2, impact scenario, lockstep.
run: $(STAMP)
	$(VENV)/bin/adbsmc run $(RUN_ARGS)

# The paper's 2-DOF study (Table 2, Figs. 3-8).
paper: $(STAMP)
	$(VENV)/bin/adbsmc paper $(RUN_ARGS)

# Every controller on the Panda (Table 3 layout): make compare SCENARIO=impact
SCENARIO ?= impact
compare: $(STAMP)
	$(VENV)/bin/adbsmc compare --scenario $(SCENARIO) $(RUN_ARGS)

test: $(STAMP) $(FSIM_STAMP)
	$(PY) -m pytest $(PYTEST_XDIST) $(PYTEST_ARGS)

venv: $(STAMP)

franka-sim: $(FSIM_STAMP)

# Debian packages of the report page, the video and their tests: chromium (headless), EGL and OSMesa
# (MuJoCo offscreen). Installed only when missing; root only (CI), others are told the apt-get command.
viz-deps:
	tools/install_viz_deps.sh

bench: $(STAMP) $(FSIM_STAMP) rt-tests
	$(VENV)/bin/adbsmc bench

# cyclictest (Debian's rt-tests): the machine's own wake-up latency in `adbsmc bench` (floor.wakeup_latency_us);
# installed with apt when missing and we are root, else the bench falls back to its own probe
rt-tests:
	@command -v cyclictest >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests; }; } || \
	  echo "cyclictest not installed (not root / no apt): adbsmc bench uses its own wake-up probe"

# Long runs (not part of make test): 10 min realtime (SCHED_FIFO where permitted) + 30 min lockstep;
# make soak SOAK_MINUTES=2 runs both phases 2 min (docs/safety.md, "Soak").
SOAK_MINUTES ?=
soak: $(STAMP)
	$(VENV)/bin/adbsmc soak $(if $(SOAK_MINUTES),--minutes $(SOAK_MINUTES),)

# The hand-written mutants of the law, the observer and the FCI rules on both paths (numpy reference and C
# kernels, each C mutant rebuilt in a scratch copy; not part of make test; docs/testing.md §1). MUTANTS_ARGS:
# e.g. --path c, --only K-frozen
MUTANTS_ARGS ?=
mutants: $(STAMP)
	$(PY) tools/law_mutations.py $(MUTANTS_ARGS)

# Repeat the graph tests N times, each in a fresh pytest session (docs/testing.md, "Repeating a test"):
# make flaky N=5 TESTS=test/graph/test_faults.py (PYTEST_ARGS go to pytest, e.g. -k name)
N ?= 5
TESTS ?= test
flaky: $(STAMP) $(FSIM_STAMP)
	$(PY) tools/flaky.py -n $(N) $(TESTS) -- -p no:xdist $(PYTEST_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check adbsmc_ros sim_bridge test tools
	$(VENV)/bin/lint-imports

# the C kernels (docs/speed.md, the compiled path) are built by the editable install: rebuild when they change
KERNEL_SRC := $(wildcard adbsmc_ros/core/*.c adbsmc_ros/core/csrc/*.[ch] adbsmc_ros/fci/*.c adbsmc_ros/fci/csrc/*.h \
  sim_bridge/*.c sim_bridge/csrc/*.h adbsmc_ros/offline/*.c)

$(STAMP): requirements.txt constraints.txt setup.py $(KERNEL_SRC)
	@if [ ! -x $(PY) ]; then \
	  py312="$$(tools/find_python312.sh)" || exit 1; \
	  echo "creating $(VENV) from $$py312"; \
	  "$$py312" -m venv $(VENV) || exit 1; \
	fi
	@echo "installing pinned dependencies into $(VENV) (first time: about a minute)"
	$(PY) -m pip install --quiet -c constraints.txt -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

$(FSIM_STAMP): requirements-franka-sim.txt constraints-franka-sim.txt tools/franka_sim_server.py
	@if [ ! -x $(FSIM_VENV)/bin/python ]; then \
	  py312="$$(tools/find_python312.sh)" || exit 1; \
	  echo "creating $(FSIM_VENV) from $$py312"; \
	  "$$py312" -m venv $(FSIM_VENV) || exit 1; \
	fi
	@echo "installing franka-sim into $(FSIM_VENV) (first time: ~15 s)"
	$(FSIM_VENV)/bin/python -m pip install --quiet -c constraints-franka-sim.txt -r requirements-franka-sim.txt
	$(FSIM_VENV)/bin/python tools/franka_sim_server.py build-mjcf $(FSIM_VENV)/fr3.xml
	@touch $(FSIM_STAMP)

clean:
	rm -rf $(VENV) $(FSIM_VENV) build install log out *.egg-info
