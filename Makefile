# adbsmc_ros: the two commands are `make run` and `make test`.
# Each creates .venv from a Python 3.12 interpreter when it is missing and installs the pinned
# dependencies (requirements.txt, versions from constraints.txt) and this package (editable).

VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
PYTEST_ARGS ?=
RUN_ARGS ?=

.PHONY: run test venv bench lint clean paper compare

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

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

venv: $(STAMP)

bench: $(STAMP)
	$(VENV)/bin/adbsmc bench

lint: $(STAMP)
	$(VENV)/bin/ruff check adbsmc_ros sim_bridge test

$(STAMP): requirements.txt constraints.txt setup.py
	@if [ ! -x $(PY) ]; then \
	  py312="$$(tools/find_python312.sh)" || exit 1; \
	  echo "creating $(VENV) from $$py312"; \
	  "$$py312" -m venv $(VENV) || exit 1; \
	fi
	@echo "installing pinned dependencies into $(VENV) (first time: about a minute)"
	$(PY) -m pip install --quiet -c constraints.txt -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

clean:
	rm -rf $(VENV) build install log out *.egg-info
