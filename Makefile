# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all demo test lint docs reproduce .venv clean
all: test

# `make .venv` alone: create the virtual environment if missing and install the project with
# its test extra. Re-installs only when pyproject.toml changes, so repeated runs are quick.
.venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/jaxshape demo

docs: $(STAMP)
	$(BIN)/python docs/api.py

lint: $(STAMP)
	$(BIN)/ruff check jaxshape tests benchmarks

# pytest exits 5 when it collected no test: treat that as a failure, never a pass.
test: lint
	$(BIN)/python -m pytest --nbmake -q -n auto --maxprocesses 4 --dist loadfile --no-loadscope-reorder; code=$$?; \
	if [ $$code -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; \
	exit $$code

# Every experiment that tests a claim of the thesis, at full size (hours on 2 cores), each
# writing benchmarks/results/ID.json; then the reproduction table regenerated from them.
reproduce: $(STAMP)
	mkdir -p benchmarks/results
	for id in $$($(BIN)/python benchmarks/table.py --list); do \
	  $(BIN)/python benchmarks/$$id.py --json benchmarks/results/$$id.json || exit 1; done
	$(BIN)/python benchmarks/table.py

clean:
	rm -rf $(VENV) jaxshape-demo .pytest_cache
