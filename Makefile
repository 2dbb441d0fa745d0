# dhc_ros: `make demo` runs the main job, `make test` the whole suite.
# Both create or update the virtual environment in .venv first.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.dhc-installed
# DDS never leaves this machine (tests, CI and demo alike).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv demo test lint docs clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt constraints.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade 'pip>=24' 'setuptools>=69,<80' wheel
	$(PY) -m pip install --quiet -r requirements-dev.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dhc demo $(DEMO_ARGS)

test: $(STAMP)
	$(VENV)/bin/ruff check dhc_ros test
	$(PY) -m pytest $(PYTEST_ARGS)

# Regenerate the parameter tables in docs/ from the nodes' tables (dhc_ros/params).
docs: $(STAMP)
	$(PY) -m dhc_ros.params.docs .

lint: $(STAMP)
	$(VENV)/bin/ruff check dhc_ros test

clean:
	rm -rf $(VENV) build install log *.egg-info
