# Two entry points for a fresh machine (see README): `make serve` and `make test`.
PY ?= python3.11
VENV ?= .venv
PIP := $(VENV)/bin/pip

.PHONY: setup setup-dev serve demo test bench

$(VENV)/bin/python:
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# Service only: numpy, scipy, onnxruntime, fastapi (no torch).
setup: $(VENV)/bin/python
	$(PIP) install -q -e '.[serve]'

# Everything: training (torch==2.13.0 CPU), simulator (open3d-cpu), tests.
setup-dev: $(VENV)/bin/python
	@command -v apt-get >/dev/null && ! ldconfig -p | grep -q libusb-1.0 && \
		(apt-get update -qq && apt-get install -y -qq libusb-1.0-0) || true
	$(PIP) install -q -e '.[serve,sim,train,las,dev,ray]'

serve: setup
	$(VENV)/bin/ugp serve

test: setup-dev
	$(VENV)/bin/python -m pytest -q

bench: setup-dev
	$(VENV)/bin/python -m bench.run_all
