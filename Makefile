# The two commands of the README: `make fly` (main job) and `make test` (the test suite).
# Each creates or reuses the virtual environment .venv and installs what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CHROMIUM := /usr/bin/chromium

.PHONY: fly test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,sweep,viz,rotorpy,gym]'
	# compile every kernel a flight runs once, into the cache next to the sources, so the
	# first flight takes seconds, not a minute of compilation (tubefly.bench.warm; a
	# failure there only leaves the cache cold)
	-$(BIN)/python -m tubefly.bench.warm
	touch $(STAMP)

# Debian's Chromium for the report's browser test (Playwright drives it; never
# `playwright install`, which downloads a browser build). Without root or apt-get the
# browser test is skipped with a one-line reason.
$(CHROMIUM):
	-@if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	else echo "chromium not installed (needs root and apt-get): the browser test will be skipped"; fi

fly: $(STAMP)
	MPLBACKEND=Agg $(BIN)/tubefly reproduce --quick --out out/reproduce

test: $(STAMP) $(CHROMIUM)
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
