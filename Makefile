# Two commands on a fresh machine: `make run` (the paper's experiments) and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv run study test test-fast soak bench lint clean

venv: $(STAMP)

# Re-install when the project's metadata, its compiled kernels or its ament layout (copied into
# the venv: wrappers, package.xml, launch files) changes; editable, so Python edits need no
# re-install.
$(STAMP): pyproject.toml hatch_build.py platform_sim/kernels.c $(shell find ros -type f)
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/run-paper-experiments --results results

# The robustness study at full size (make run does a smaller one), then the report again.
study: $(STAMP)
	$(VENV)/bin/robustness-study --full --results results

test: $(STAMP)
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
