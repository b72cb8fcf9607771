# omnical: two commands on a fresh machine, `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed
# pytest-xdist workers (one per core; a test module stays in one worker, so its fixtures are
# built once). TEST_WORKERS=0 runs the suite in one process.
TEST_WORKERS ?= auto

.PHONY: demo test lint bench clean venv datasets

# PYTHONWARNINGS: setuptools' notice on every editable install (folders named like the package)
# is not ours to act on; the build's other warnings still show.
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation" \
		$(PY) -m pip install --quiet -c constraints.txt -e '.[dev,dist]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m calib.demo

lint: $(STAMP)
	$(VENV)/bin/ruff check calib sim tests benchmarks
	$(VENV)/bin/mypy calib sim

test: $(STAMP) lint
	OMNICAL_FAST=1 $(VENV)/bin/pytest -q -n $(TEST_WORKERS) --nbmake notebooks
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --dist loadfile

datasets: $(STAMP)
	$(PY) -m sim.datasets

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache demo-output
