# fdi-symbolic — every target builds its own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all venv test demo lint bench codegen notebooks lab clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

# the whole suite; it includes the notebooks (tests/test_notebooks.py), which `make notebooks` runs alone
test: $(STAMP)
	$(PY) -m pytest

notebooks: $(STAMP)
	$(PY) -m pytest tests/test_notebooks.py

lab: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,notebooks]'
	$(VENV)/bin/jupyter lab notebooks

demo: $(STAMP)
	$(VENV)/bin/fdi-symbolic demo

lint: $(STAMP)
	$(PY) -m ruff check fdi_symbolic tests bench

bench: $(STAMP)
	$(PY) bench/run.py


codegen: $(STAMP)
	$(VENV)/bin/fdi-symbolic codegen-all models generated

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis out build *.egg-info
