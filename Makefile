# Two commands on a fresh machine: `make run` (the paper's experiments) and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# A real Foxglove client for the bridge's tests (tests/live/js): @foxglove/ws-protocol on Node,
# installed into the venv where npm is found; without it those tests skip, saying why.
NODE_CLIENT := $(VENV)/node/node_modules/@foxglove/ws-protocol/package.json

.PHONY: venv run study test test-fast soak bench lint clean

venv: $(STAMP) $(NODE_CLIENT)

# The modules Cython compiles (hatch_build.COMPILED) and their .pxd files.
COMPILED := $(shell sed -n 's/^    "\(.*\.py\)",$$/\1/p' hatch_build.py)
TYPED := $(COMPILED) $(COMPILED:.py=.pxd) servo_controller/laws/common.pxd

# Re-install when the project's metadata, a compiled module or its ament layout (copied into
# the venv: wrappers, package.xml, launch files) changes; editable, so other Python edits need
# no re-install (a compiled module's .so shadows its .py until it is rebuilt).
$(STAMP): pyproject.toml hatch_build.py $(wildcard $(TYPED)) $(shell find ros -type f)
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

$(NODE_CLIENT):
	@if command -v npm >/dev/null 2>&1; then \
	  npm install --silent --no-audit --no-fund --fetch-retries=1 --prefix $(VENV)/node \
	    @foxglove/ws-protocol@0.8.0 ws@8 \
	  || echo "note: npm could not install @foxglove/ws-protocol: its client tests will skip"; \
	else echo "note: no npm: the tests with @foxglove/ws-protocol's client will skip"; fi

run: $(STAMP)
	$(VENV)/bin/run-paper-experiments --results results

# The robustness study at full size (make run does a smaller one), then the report again.
study: $(STAMP)
	$(VENV)/bin/robustness-study --full --results results

test: $(STAMP) $(NODE_CLIENT)
	$(PY) -m pytest -q -p no:cacheprovider tests examples

# 30 minutes of simulated time through the lockstep graph under seeded faults (not in `make test`,
# which runs a short version: tests/faults/test_soak.py); docs/faults.md gives the figures.
soak: $(STAMP)
	rm -rf results/soak
	$(PY) -m experiment_runner.soak --output results/soak --sim-seconds 1800

test-fast: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider -m "not graph" tests

bench: $(STAMP)
	$(PY) -m benchmarks.run --results results

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) results
