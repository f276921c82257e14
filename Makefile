# The two commands of the README: `make fly` (main job) and `make test` (the test suite).
# Each creates or reuses the virtual environment .venv and installs what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: fly test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,sweep]'
	touch $(STAMP)

fly: $(STAMP)
	MPLBACKEND=Agg $(BIN)/tubefly reproduce --quick --out out/reproduce

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/lint-imports
	MPLBACKEND=Agg $(BIN)/python -m pytest -q tests/unit
	MPLBACKEND=Agg $(BIN)/python -m pytest -q tests/integration

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples

bench: $(STAMP)
	$(BIN)/tubefly bench

clean:
	rm -rf $(VENV) out build dist src/*.egg-info
