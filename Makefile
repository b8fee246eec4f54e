# Two commands on a fresh machine: `make run` (the paper's experiments) and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv run study test test-fast bench lint clean

venv: $(STAMP)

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

run: $(STAMP)
	$(VENV)/bin/run-paper-experiments --results results

# The robustness study at full size (make run does a smaller one), then the report again.
study: $(STAMP)
	$(VENV)/bin/robustness-study --full --results results

test: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider tests examples

test-fast: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider -m "not graph" tests

bench: $(STAMP)
	$(PY) -m benchmarks.run --results results

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) results
