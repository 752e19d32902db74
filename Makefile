# The whole set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install install-baselines bench benchmark benchmark-quick benchmark-sensors paper paper-small clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# open3d-cpu (the FPFH+RANSAC baseline) needs libusb on a fresh Debian machine.
$(VENV)/.baselines: $(STAMP)
	@if ! ldconfig -p | grep -q libusb-1.0; then \
		(apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null 2>&1 \
		|| echo "warning: could not apt-get install libusb-1.0-0; the fpfh baseline may be unavailable"; \
	fi
	$(BIN)/python -m pip install -q -e '.[baselines,dev]' || echo "warning: open3d-cpu not installed; fpfh tests will skip"
	$(BIN)/python -m pip install -q -e '.[distributed]' || echo "warning: ray not installed; the ray build-map tests will skip"
	touch $(VENV)/.baselines

install-baselines: $(VENV)/.baselines

demo: $(STAMP)
	$(BIN)/oreos demo --out demo_out

# Two test processes (pytest-xdist; a file's tests stay in one, in order: the README's blocks build on each
# other); PYTEST_ARGS= runs them in this process alone.
PYTEST_ARGS ?= -n 2 --dist loadfile
test: $(VENV)/.baselines
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

# The learning benchmark (docs/results.md): `benchmark` is the full run that writes the page,
# `benchmark-quick` the few-minute check CI runs (its page stays in out/). Both need the baselines extra (FPFH).
benchmark: $(VENV)/.baselines
	$(BIN)/oreos benchmark --mode full --data data/benchmark --out out/benchmark-full --docs docs/results.md

benchmark-quick: $(VENV)/.baselines
	$(BIN)/oreos benchmark --mode quick --data data/benchmark-quick --out out/benchmark-quick

# A world for each sensor family (VLP-16, OS1-64, OS0-64, Livox Avia), the same rows and targets (docs/sensors.md).
benchmark-sensors: $(VENV)/.baselines
	$(BIN)/oreos benchmark --mode sensors --data data/benchmark-sensors --out out/benchmark-sensors --docs docs/sensors.md

# The paper's experiments (docs/paper.md): `paper` at the paper's sizes (hours on 2 cores), `paper-small` the
# same rows and sweep on coarser worlds, 30 queries each (about 30 minutes on a shared 2-core machine).
paper: $(VENV)/.baselines
	$(BIN)/oreos benchmark --mode paper --data data/paper --out out/paper --docs docs/paper.md

paper-small: $(VENV)/.baselines
	$(BIN)/oreos benchmark --mode paper-small --data data/paper --out out/paper-small --docs docs/paper.md

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) demo_out .pytest_cache
