# fdi-symbolic — every target builds its own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all venv test demo lint bench codegen embedded notebooks lab clean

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

# every generated filter in single precision, cross-built for a Cortex-M4F beside a hand-written float loop
# (size, stack, calls, instructions per sample on QEMU, accuracy): a table in bench/results.md.  Installs Debian's
# gcc-arm-none-eabi and qemu-system-arm when they are missing and apt-get can; without them it says so.
embedded: $(STAMP)
	@command -v arm-none-eabi-gcc >/dev/null || { command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ] && \
	  apt-get install -y -q gcc-arm-none-eabi qemu-system-arm >/dev/null; } || true
	$(PY) bench/embedded.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis out build *.egg-info
