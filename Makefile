# dhc_ros: `make demo` runs the main job, `make test` the whole suite.
# Both create or update the virtual environment in .venv first.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.dhc-installed
# DDS never leaves this machine (tests, CI and demo alike).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv demo test lint docs clean sysdeps noble-test mutation

venv: $(STAMP)

$(STAMP): requirements.txt requirements-tools.txt requirements-dev.txt constraints.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade 'pip>=24' 'setuptools>=69,<80' wheel
	$(PY) -m pip install --quiet -r requirements-dev.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/dhc demo $(DEMO_ARGS)

test: $(STAMP) sysdeps
	$(VENV)/bin/ruff check dhc_ros test launch tools
	$(PY) -m pytest $(PYTEST_ARGS)
	PYTHON=$(PYTHON) bash .ci/noble-test $(NOBLE_PYTEST_ARGS)

# The library-dependent tests (core, params, msgs, behavior, bag and one closed loop) on Ubuntu
# Noble's numpy, OpenCV, scikit-image, matplotlib, scipy and PyYAML (constraints-noble.txt),
# in their own venv .venv-noble.
noble-test:
	PYTHON=$(PYTHON) bash .ci/noble-test $(NOBLE_PYTEST_ARGS)

# The two-host tests (test/test_two_hosts.py) make network namespaces (ip, from iproute2) and
# load the link firewall (nft, from nftables). As root with apt-get, install what is missing;
# otherwise, or if the install fails, those tests skip and say why.
sysdeps:
	@if ! command -v ip >/dev/null 2>&1 || ! command -v nft >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	      iproute2 nftables >/dev/null) || echo 'note: could not install iproute2/nftables: the two-host tests will skip'; \
	  else echo 'note: ip or nft missing and not root with apt-get: the two-host tests will skip'; fi; \
	fi

# Regenerate the parameter tables in docs/ from the nodes' tables (dhc_ros/params).
docs: $(STAMP)
	$(PY) -m dhc_ros.params.docs .

# Mutation testing of the control and vision core (tools/mutation.py, docs/mutation.md): slow, so
# not part of `make test`. MUTATION_ARGS picks targets or options, e.g. MUTATION_ARGS='control ramp'.
mutation: $(STAMP)
	$(PY) tools/mutation.py $(MUTATION_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check dhc_ros test launch tools

clean:
	rm -rf $(VENV) .venv-noble build install log *.egg-info
