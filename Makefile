# Two commands: `make demo` and `make test`. Each creates .venv if needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test
LSTAMP := $(VENV)/.installed-lint

.PHONY: demo test lint explore venv bench clean check-min mutate

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# setuptools' note on every editable install with a package_dir map ("Editable installation ... be careful with
# folders named as your package"), information only: kept out of make demo's output
QUIET_EDITABLE := PYTHONWARNINGS="ignore:Editable installation"

$(STAMP): $(BIN)/python pyproject.toml
	$(QUIET_EDITABLE) $(BIN)/python -m pip install --quiet -e .
	touch $@

$(TSTAMP): $(STAMP)
	$(QUIET_EDITABLE) $(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

$(LSTAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[lint]'
	touch $@

# The project's modules compiled to bytecode (__pycache__, ignored by git), only those changed since: where
# PYTHONDONTWRITEBYTECODE is set (this machine's image sets it) every process would compile them from source
# again, 0.6 of the 1.2 CPU seconds of a short `phd launch` and 0.2 of each node's 0.6 (docs/performance.md)
BYTECODE := $(BIN)/python -m compileall -q -j 0 passive_haptics nodes messages > /dev/null

venv: $(STAMP)

demo: $(STAMP)
	$(BYTECODE)
	$(BIN)/phd launch launch/virtual_wall.toml

test: $(TSTAMP)
	$(BYTECODE)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder  # one worker per core; a test file stays on one worker, the slowest files first (tests/conftest.py)

# mistakes a reader should not have to find: unused names, shadowed loops, late-bound closures ([tool.ruff])
lint: $(LSTAMP)
	$(BIN)/ruff check .

# the property tests on fresh random examples (CI runs a fixed sequence of them)
explore: $(TSTAMP)
	HYPOTHESIS_PROFILE=explore $(BIN)/python -m pytest -q -p no:cacheprovider -m "not process" $$(grep -l hypothesis tests/test_*.py)

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/bench_mechanism.py
	$(BIN)/python benchmarks/bench_bus.py

# mutation testing of the safety-critical code (docs/safety.md, "Mutation testing"): mutmut in a copy of the
# tree laid out as installed (messages/, nodes/ and launch/ inside passive_haptics/, so that the tests import
# the mutants), each mutant against the unit tests that reach it, then the kill rate per module (exit 1 when any
# module is below 90 %). MUTATE_MODULES=guard,launch: only those modules of the scope (tools/mutation_report.py)
MUTATE := build/mutate
MUTATE_MODULES :=
mutate: $(TSTAMP)
	$(BIN)/python -m pip install --quiet -r tools/mutate/requirements.txt
	rm -rf $(MUTATE) && mkdir -p $(MUTATE)
	cp -r passive_haptics tests docs launch $(MUTATE)/
	cp -r messages $(MUTATE)/passive_haptics/messages
	cp -r nodes $(MUTATE)/passive_haptics/nodes
	cp -r launch $(MUTATE)/passive_haptics/launch
	cp tools/mutate/pyproject.toml $(MUTATE)/
	find $(MUTATE) -name __pycache__ -prune -exec rm -rf {} +
	cd $(MUTATE) && set -f && HYPOTHESIS_PROFILE=mutate nice -n 15 $(CURDIR)/$(BIN)/mutmut run $$($(CURDIR)/$(BIN)/python $(CURDIR)/tools/mutation_report.py --scope $(if $(MUTATE_MODULES),--modules $(MUTATE_MODULES))) > mutmut.log 2>&1
	$(BIN)/python tools/mutation_report.py $(MUTATE) --survivors $(if $(MUTATE_MODULES),--modules $(MUTATE_MODULES))

# the lowest version of every dependency pyproject.toml allows (tools/min_constraints.py), installed into
# .venv-min, then the tests that need no processes: a lower bound below an API the code uses fails here
MIN := .venv-min
# the compiled dependencies: from wheels only, so that a lower bound without one fails here at once (no compiler)
MIN_BINARY := pyzmq,msgpack,numpy,zstandard,lz4,matplotlib,pandas,orjson,websockets,foxglove-sdk
check-min:
	$(PYTHON) -m venv $(MIN)
	$(PYTHON) tools/min_constraints.py > $(MIN)/constraints.txt
	$(MIN)/bin/python -m pip install --quiet --only-binary=$(MIN_BINARY) -c $(MIN)/constraints.txt -e '.[test]'
	cat $(MIN)/constraints.txt
	$(MIN)/bin/python -m compileall -q -j 0 passive_haptics nodes messages > /dev/null
	HYPOTHESIS_PROFILE=min PHD_TESTS_START_NO_PROCESS=1 $(MIN)/bin/python -m pytest -q -n 2 --dist loadfile -m "not process" -p no:cacheprovider -rfE  # a test that starts a process is skipped (tests/conftest.py)

clean:
	rm -rf $(VENV) $(MIN) build *.egg-info runs
