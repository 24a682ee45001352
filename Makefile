# Two entry points for a fresh machine (see README): `make serve` and `make test`.
PY ?= python3.11
VENV ?= .venv
PIP := $(VENV)/bin/pip
# Every install takes its exact versions from the lock (see `make lock`).
LOCKED := -c constraints.txt
EXTRAS := serve,sim,train,las,dev,ray,bench

.PHONY: setup setup-dev serve test test-fast lint bench lock

$(VENV)/bin/python:
	$(PY) -m venv $(VENV)
	$(PIP) install -q $(LOCKED) --upgrade pip

# Service only: numpy, scipy, onnxruntime, fastapi (no torch).
setup: $(VENV)/bin/python
	$(PIP) install -q $(LOCKED) -e '.[serve]'

# Everything: training (torch==2.13.0 CPU), simulator (open3d-cpu), tests. From Debian when
# missing: libusb (open3d-cpu) and the headless Chromium + chromedriver of tests/test_web_page.py.
setup-dev: $(VENV)/bin/python
	@command -v apt-get >/dev/null && ! ldconfig -p | grep -q libusb-1.0 && \
		(apt-get update -qq && apt-get install -y -qq libusb-1.0-0) || true
	@command -v apt-get >/dev/null && ! command -v chromedriver >/dev/null && \
		(apt-get update -qq && apt-get install -y -qq chromium chromium-driver) || true
	$(PIP) install -q $(LOCKED) -e '.[serve,sim,train,las,dev,ray]'

serve: setup
	$(VENV)/bin/ugp serve

test: setup-dev
	$(VENV)/bin/python -m pytest -q

# The tests that need neither torch nor long runs (markers in pyproject.toml), on every extra but
# train: under a minute. Modules marked torch are skipped (not imported) where torch is absent.
test-fast: $(VENV)/bin/python
	$(PIP) install -q $(LOCKED) -e '.[serve,sim,las,dev,ray]'
	$(VENV)/bin/python -m pytest -q -m "not torch and not slow"

# Style and types, configured in pyproject.toml ([tool.ruff], [tool.mypy]); .ci/run runs it.
lint: setup-dev
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# Speed and memory of the pipeline on one 64-beam pair (bench/bench_pipeline.py); the other
# benchmarks (peers, matching, preprocessing, simulator) run as `python -m bench.NAME`.
bench: setup-dev
	$(VENV)/bin/python -m bench.bench_pipeline --model ugp_core/assets/ugp_compact.onnx

# Re-resolve the lock: a throw-away venv gets the newest versions pyproject's ranges allow for every
# extra, and constraints.txt becomes its freeze. Run `make test` on the result before committing it.
lock:
	rm -rf .lock-venv
	$(PY) -m venv .lock-venv
	.lock-venv/bin/pip install -q --upgrade pip
	.lock-venv/bin/pip install -q '.[$(EXTRAS)]'
	{ sed -n '1,/^# Refresh/p' constraints.txt; .lock-venv/bin/pip freeze --all --exclude-editable | \
		grep -v '^ugp '; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf .lock-venv build
