# The two commands of the README: `make demo` and `make test`. Both create their own
# virtual environment (.venv) with Python 3.11+ and pip, and install the project into it,
# at the versions of constraints.txt: the dependency set the suite was run with
# (docs/testing.md). `make test-fast` is the inner loop's subset; `make test-latest` runs
# the suite against the newest releases, in a venv of its own, to report what they change.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BASE_STAMP := $(VENV)/.installed-base
CONSTRAINTS := constraints.txt
LATEST_VENV ?= .venv-latest
FMU_DIR ?= build/fmus
RESULTS ?= results

.PHONY: install fmus test test-fast test-latest demo bench clean

install: $(STAMP)

# The default install (what the README says a user needs: `pip install .`) for the demo,
# the FMUs and the benchmark; the test extras (synthesis, pytest, ruff, other tools) on top
# for the tests. Both in one venv: the tests' install is a superset of the demo's.
$(BASE_STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) --upgrade pip
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e .
	touch $@

$(STAMP): $(BASE_STAMP)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[test]'
	touch $@

fmus: $(BASE_STAMP)
	$(BIN)/python build_fmu.py --out $(FMU_DIR)
	$(BIN)/python -m harness check $(FMU_DIR)

test: $(STAMP)
	$(BIN)/python -m pytest

# Everything not marked slow (pyproject.toml, [tool.pytest.ini_options] markers).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

# A fresh venv at the newest releases (no constraints), the whole suite; prints which
# versions differ from constraints.txt, and exits with pytest's status.
test-latest:
	rm -rf $(LATEST_VENV)
	$(PYTHON) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST_VENV)/bin/python -m pip install --quiet -e '.[test]'
	@$(LATEST_VENV)/bin/python -m pip freeze --exclude-editable | LC_ALL=C sort > $(LATEST_VENV)/freeze.txt
	@echo "newest releases that differ from $(CONSTRAINTS):"
	@grep -v '^#' $(CONSTRAINTS) | LC_ALL=C sort | LC_ALL=C comm -13 - $(LATEST_VENV)/freeze.txt | sed 's/^/  /'
	$(LATEST_VENV)/bin/python -m pytest -p no:cacheprovider

demo: fmus
	$(BIN)/python -m harness compare --fmus $(FMU_DIR) --out $(RESULTS)

bench: fmus
	$(BIN)/python -m harness bench --fmus $(FMU_DIR)

clean:
	rm -rf build $(RESULTS) .pytest_cache $(LATEST_VENV)
