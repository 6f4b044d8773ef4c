# Two entry points do all set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
WEB_STAMP := web/node_modules/.package-lock.json
JS_STAMP := tests/js/node_modules/.package-lock.json
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: run test test-fast lint reproduce bench soak dist browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# uPlot for the dashboard, from the npm registry (nothing from a CDN at run time)
$(WEB_STAMP): web/package.json web/package-lock.json
	npm ci --prefix web --no-audit --no-fund --silent

# @mcap/core, Foxglove's reader, to check our files as the viewers read them
$(JS_STAMP): tests/js/package.json tests/js/package-lock.json
	npm ci --prefix tests/js --no-audit --no-fund --silent

# Debian's chromium for the browser tests (Playwright's own browser download does not work here)
browser:
	@command -v chromium >/dev/null || { $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq chromium >/dev/null; }

run: $(STAMP) $(WEB_STAMP)
	$(BIN)/nxt-balance serve --plant sim

# ruff everywhere; mypy --strict on the numerics and the protocol, mypy's default checks on the service
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy --strict sim nxt_link
	$(BIN)/mypy service

# the unit layer on both cores, then the real-time tests (servers, browsers, node) alone, in order:
# they keep wall-clock deadlines and must not share the machine with CPU-bound tests
test: lint $(WEB_STAMP) $(JS_STAMP) browser
	$(BIN)/python -m pytest -q -m "not slow" -n 2
	$(BIN)/python -m pytest -q -m slow

# the unit layer: no real servers, browsers, node or builds
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

reproduce: $(STAMP)
	$(BIN)/nxt-balance reproduce --out out/reproduce

# the wheel, with the dashboard and its chart library inside
dist: $(STAMP) $(WEB_STAMP)
	$(BIN)/python -m build --wheel --no-isolation --outdir dist .

# each a module of the benchmarks package, run from the root (they import the tests' helpers as tests.helpers)
bench: $(STAMP)
	$(BIN)/python -m benchmarks.bench_sim
	$(BIN)/python -m benchmarks.bench_link
	$(BIN)/python -m benchmarks.bench_loop
	$(BIN)/python -m benchmarks.bench_offline
	$(BIN)/python -m benchmarks.bench_robustness
	$(BIN)/python -m benchmarks.bench_balance_emulated

# every safety scenario of issue 12 at full size (~4 min): a table of expected vs observed
soak: $(STAMP)
	$(BIN)/python -m benchmarks.soak_reliability
