# vlink: two commands on a fresh machine with Python 3.11:
#   make demo   create .venv, install everything, run the pipeline's demo on the shipped model
#   make test   create or update .venv if needed, run the test suite
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.vlink-installed
# Tests run on both cores; each test module pins its own torch threads.
PYTEST_ARGS ?= -n 2 --dist loadfile

.PHONY: demo test lint format bench mutate clean venv ray

venv: $(STAMP)

# torch and torchvision go first: pip keeps every wheel it downloaded until the command
# ends, so installing all in one step peaks ~4 GB higher (15.5 GB against 11.5 GB).
$(STAMP): pyproject.toml constraints.txt scripts/system_deps.sh scripts/check_disk.py
	@bash scripts/system_deps.sh
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "vlink needs Python 3.11, found " + sys.version.split()[0]'
	@$(PYTHON) scripts/check_disk.py $(VENV)
	@# a venv left half-made (no pip: python3-venv was missing) or by another Python is remade
	@$(BIN)/python -c 'import sys, pip; assert sys.version_info[:2] == (3, 11)' 2>/dev/null \
		|| { rm -rf $(VENV); $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24" "setuptools>=71,<81" wheel
	$(BIN)/python -m pip install --quiet -c constraints.txt torch torchvision
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev,devices]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/vlink demo

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# the optional Ray backend of the studies (`vlink run ... --backend ray`)
ray: $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[ray]'

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# mutation testing of detector/postprocess.py (mutmut, one core, about 5 min): lists the
# mutants no test killed (docs/testing.md)
mutate: $(STAMP)
	$(BIN)/python -m pip install --quiet "mutmut==3.8.1"
	$(BIN)/python scripts/mutate.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
