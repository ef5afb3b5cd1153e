# The README's two commands. Both work on a fresh machine with only python3.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: up test lint bench chromium bytecode clean

# The project's packages (what `bytecode` compiles and `lint` checks, with the tests).
PACKAGES := vdc_core plant_sim services dashboard benchmarks scenarios experiments faultsuite bridgecheck record_replay

$(STAMP): pyproject.toml deploy/requirements.lock
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c deploy/requirements.lock -e '.[dev]'  # runtime deps as locked (deploy/README.md)
	$(PY) -m pip install -q --no-deps --upgrade --target $(VENV)/oracles 'scipy>=1.11'  # the tests' oracle (pyproject.toml)
	touch $(STAMP)

# The project's bytecode, written once: where PYTHONDONTWRITEBYTECODE is set (CI, many container
# images) Python never writes it, and every process the tests or `wmm up` start would compile
# the sources again (~0.4 s of CPU each; docs/verification.md "The test suite").
bytecode: $(STAMP)
	$(PY) -m compileall -q -j 0 $(PACKAGES) >/dev/null

# Every service plus the dashboard on localhost (Ctrl-C stops them all).
up: $(STAMP) bytecode
	$(VENV)/bin/wmm up

# Debian's chromium for the dashboard's browser tests, and node for the one test that runs
# the page's drawing code alone (installed as root where missing).
chromium:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; } || \
	  echo "chromium missing (not root): the dashboard browser tests will fail"
	@command -v node >/dev/null || { [ "$$(id -u)" = 0 ] && apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q nodejs; } || \
	  echo "node missing (not root): tests/dashboard/test_torque_plot.py's page test will fail"

# The whole suite: the layering contracts (import-linter, pyproject.toml), then every test
# but the real-time ones in one pool of two workers (pytest-xdist, one per core; the long
# in-process runs first, tests/conftest.py; the tests of an xdist group, or of a lockstep
# file, on one worker), then the real-time ones (marker realtime: wall-clock rates and
# latencies) one at a time. A real-time test that fails runs once more (pytest-rerunfailures;
# the summary counts the reruns and names them, -raR): on a shared host one wall-clock window in 32
# tests can fall short by chance, and a wrong law or node fails both runs.
test: $(STAMP) chromium bytecode
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q -m "not realtime" -n 2 --dist loadgroup --no-loadscope-reorder --durations=15
	$(PY) -m pytest -q -m realtime --durations=10 --reruns 1 -raR

lint: $(STAMP)
	$(VENV)/bin/ruff check $(PACKAGES) tests
	$(VENV)/bin/lint-imports

bench: $(STAMP)
	$(VENV)/bin/wmm bench control --json
	$(VENV)/bin/wmm bench scaling --json

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache
