# The two commands of the README. Each creates .venv from nothing when it is missing.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test test-full lint docs bench clean

$(STAMP): pyproject.toml scripts/setup_env.sh $(wildcard requirements/py3*.txt)
	bash scripts/setup_env.sh $(VENV)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/semial demo

# The fast tier (unit and integration tests, minutes); test-full: the tests marked slow
# (end-to-end campaigns, sweeps on Ray, notebooks, the wheel), ~25 min serially. With
# `-n 2 --dist loadgroup` (pytest-xdist; groups in tests/conftest.py) it took 14 min once
# and timed out a notebook cell once (two torch processes on two cores), so it stays serial.
test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" --durations=15

test-full: $(STAMP)
	$(PY) -m pytest -q -m slow --durations=15

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The docs site (docs/, mkdocs.yml) with the API reference from the docstrings; --strict:
# a broken link or a missing module fails.
docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict --quiet

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache site
