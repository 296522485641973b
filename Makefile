# fdi-symbolic — every target builds its own virtual environment from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all venv test demo lint bench codegen embedded notebooks lab clean fuzz docs

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

# the documentation (docs/): Sphinx with numpydoc and myst-nb, the notebooks rendered as committed; warnings are
# errors.  The docs extra goes into the same .venv.
DOCS_STAMP := $(VENV)/.installed-docs
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,docs]'
	touch $(DOCS_STAMP)

# the whole suite; it includes the notebooks (tests/test_notebooks.py), which `make notebooks` runs alone, and the
# wheel installed into a fresh environment (tests/test_wheel.py); then the documentation, warnings as errors
test: $(DOCS_STAMP)
	$(PY) -m pytest
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html

# the design on 2,000 random plants of every family up to 10x5 (symbolic up to 4x2), checked independently of the
# design code (tests/fuzz_plants.py); FUZZ_EXAMPLES and FUZZ_SEED override the count and the seed it prints
FUZZ_EXAMPLES ?= 2000
fuzz: $(STAMP)
	@seed=$${FUZZ_SEED:-$$(date +%s)}; \
	echo "fuzz: $(FUZZ_EXAMPLES) plants up to 10x5 (symbolic up to 4x2), hypothesis seed $$seed"; \
	FDI_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) FDI_FUZZ_MAX=10x5 FDI_FUZZ_MAX_SYMBOLIC=4x2 \
	  $(PY) -m pytest tests/test_design_fuzz.py -k every_family --hypothesis-seed=$$seed --hypothesis-show-statistics \
	  -p no:cacheprovider; status=$$?; echo "fuzz: seed $$seed, exit $$status"; exit $$status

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

docs: $(DOCS_STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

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
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis out build *.egg-info docs/_build docs/api/generated docs/notebooks
