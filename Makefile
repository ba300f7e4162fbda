# Two commands for a newcomer:  `make run` (set up, then run case 1) and `make test`.
# Both create .venv with python3.12 on first use and are quick when it already exists.

VENV   := .venv
STAMP  := $(VENV)/.installed
# python3.12 from PATH, else from pyenv; override with `make PYTHON=/path/to/python3.12`.
PYTHON ?= $(shell for p in python3.12 $$HOME/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12; do \
             $$p -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null && { echo $$p; break; }; done)
CASE   ?= case1
MPI_N  ?= 2
# serial tests on this many processes (pytest-xdist; each test file on one of them, so that its module
# fixtures run once): `make test TEST_N=1` runs them in this process
TEST_N ?= 2

.PHONY: run test test-serial test-mpi setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "python3.12 not found: install it or run make PYTHON=/path/to/python3.12"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[dolfinx,test,view]'
	@touch $@

run: $(STAMP)
	$(VENV)/bin/hatching run $(CASE) --out results/$(CASE)

test: test-serial test-mpi

test-serial: $(STAMP)
	$(VENV)/bin/python -m pytest -m "not slow" $(if $(filter-out 1,$(TEST_N)),-n $(TEST_N) --dist loadfile) $(PYTEST_ARGS)

# Tests marked `mpi` again on MPI_N ranks; pytest's "no tests collected" (exit 5) is not a failure.
test-mpi: $(STAMP)
	$(VENV)/bin/mpiexec -n $(MPI_N) $(VENV)/bin/python -m pytest -m "mpi and not slow" -q -p no:cacheprovider $(PYTEST_ARGS); \
	  rc=$$?; if [ $$rc -eq 5 ]; then echo "no MPI tests collected"; exit 0; fi; exit $$rc

clean:
	rm -rf $(VENV) results .pytest_cache
