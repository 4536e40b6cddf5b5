# The README's two commands are `make run` and `make test`; both create .venv/ when it is missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run demo test test-fast lint docs bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# torch first and pinned: the CPU build on local disk (an unpinned torch pulls a CUDA build)
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: train the quick preset (a few minutes on 2 cores), then evaluate it on every data/ set.
run: $(STAMP)
	rm -rf runs/quick
	$(PY) train.py --preset quick --run-dir runs/quick
	$(PY) evaluate.py --checkpoint runs/quick --out runs/quick/eval

demo: $(STAMP)
	$(PY) -m gnncoord demo

# Two passes: the tests marked ray load both cores (a local Ray instance, subprocesses), so they run
# alone after the parallel pass, where they would skew the wall-clock limits other tests check.
test: $(STAMP)
	$(PY) -m pytest -n 2 -q -m "not ray"
	$(PY) -m pytest -q -m ray

test-fast: $(STAMP)
	$(PY) -m pytest -n 2 -q -m "not slow and not ray"

lint: $(STAMP)
	$(VENV)/bin/ruff check gnncoord tests benchmarks experiments train.py evaluate.py

# The documentation site (mkdocs.yml): strict, so a broken link, anchor or API reference fails; the site goes to runs/site/.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir runs/site

bench: $(STAMP)
	$(PY) benchmarks/solvers.py
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
