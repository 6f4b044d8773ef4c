# Two entry points do all set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
WEB_STAMP := web/node_modules/.package-lock.json
JS_STAMP := tests/js/node_modules/.package-lock.json
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: run test test-ready test-fast lint reproduce bench soak dist browser compiled

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# uPlot from the npm registry: the tests check that web/vendor/uplot is its built file, byte for byte
$(WEB_STAMP): web/package.json web/package-lock.json
	npm ci --prefix web --no-audit --no-fund --silent

# @mcap/core, Foxglove's reader, to check our files as the viewers read them
$(JS_STAMP): tests/js/package.json tests/js/package-lock.json
	npm ci --prefix tests/js --no-audit --no-fund --silent

# Debian's chromium for the browser tests (Playwright's own browser download does not work here)
browser:
	@command -v chromium >/dev/null || { $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq chromium >/dev/null; }

# numba's compiled code into its cache, once per machine and after a change of the code (a line per part, with
# its time; cached parts load in a second or two)
compiled: $(STAMP)
	$(BIN)/nxt-balance compile

# the service at once: its start-up compiles the loop's part itself (it says so), while the other parts compile
# beside it at a lower priority (the first robustness estimate or reproduction finds them done).  On an empty
# cache it answered on its port after 19.7-23.4 s (median 20.4) against 26.1-28.2 s (27.3) with the loop's part
# compiled first and then the service (farm-bench, three pairs); without the nice, 20.1-32.8 s
run: $(STAMP)
	{ nice -n 10 $(BIN)/nxt-balance compile --skip loop --jobs 1 & } ; exec $(BIN)/nxt-balance serve --plant sim

# ruff everywhere; mypy in one run: strict on the numerics and the protocol, its default checks on the service
# (pyproject.toml says which)
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy sim nxt_link service

# what the suite needs, made side by side: the downloads (npm, Debian's chromium) wait on the network while
# pip, the lint and the compile keep the cores busy
test-ready: lint $(WEB_STAMP) $(JS_STAMP) browser compiled

# everything on both cores (the unit layer, servers, browsers, node, builds), then the tests that assert on a
# loop keeping wall-clock deadlines alone: they must not share the machine with CPU-bound tests
test:
	$(MAKE) --no-print-directory -j4 -Oline test-ready
	$(BIN)/python -m pytest -q -m "not realtime" -n 2
	$(BIN)/python -m pytest -q -m realtime

# the unit layer: no real servers, browsers, node or builds, no wall-clock deadline
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow and not realtime"

reproduce: compiled
	$(BIN)/nxt-balance reproduce --out out/reproduce

# the wheel, with the dashboard and its chart library inside (vendored: plain `pip wheel .` carries it too)
dist: $(STAMP)
	$(BIN)/python -m build --wheel --no-isolation --outdir dist .

# each a module of the benchmarks package, run from the root (they import the tests' helpers as tests.helpers)
bench: $(STAMP)
	$(BIN)/python -m benchmarks.bench_sim
	$(BIN)/python -m benchmarks.bench_link
	$(BIN)/python -m benchmarks.bench_loop
	$(BIN)/python -m benchmarks.bench_offline
	$(BIN)/python -m benchmarks.bench_robustness
	$(BIN)/python -m benchmarks.bench_tune
	$(BIN)/python -m benchmarks.bench_balance_emulated
	$(BIN)/python -m benchmarks.bench_truer_robot
	$(BIN)/python -m benchmarks.bench_loop_isolation
	$(BIN)/python -m benchmarks.bench_idle_wakeup
	$(BIN)/python -m benchmarks.rehearse_identification

# every safety scenario of issue 12 at full size (~4 min): a table of expected vs observed
soak: $(STAMP)
	$(BIN)/python -m benchmarks.soak_reliability
