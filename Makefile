# castopt — two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MPLBACKEND := Agg

.PHONY: install demo test test-fast test-slow bench lint docs clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,bench,docs]'
	touch $(STAMP)

install: $(STAMP)

## demo: install, run the main job on the embedded default problems, write figures + summary to out/
demo: $(STAMP)
	$(VENV)/bin/castopt reproduce --quick --out out

## test: install and run the whole default test suite (slow tests excluded)
test: $(STAMP)
	$(PY) -m pytest -n 2 -m "not slow" -q

test-slow: $(STAMP)
	$(PY) -m pytest -n 2 -m slow -q

## bench: run every benchmark; each writes bench/results/<name>.md and .json
bench: $(STAMP)
	$(PY) bench/run.py

## docs: install and build the documentation site into docs/_build/html (warnings are errors;
## the notebooks are executed, cached by their code in docs/_build/.jupyter_cache)
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

lint: $(STAMP)
	$(VENV)/bin/ruff check castopt tests bench

clean:
	rm -rf out .pytest_cache docs/_build docs/api/generated
