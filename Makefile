# `make demo` and `make test` work on a fresh machine: each creates .venv and installs what it needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
DAQ    := $(VENV)/bin/daq
STAMP  := $(VENV)/.installed
# Debian packages the firmware build and its simulator tests need.
APT_FIRMWARE := gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev

.PHONY: all venv demo test test-all bench bench-check docs firmware firmware-deps clean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

firmware-deps:
	@scripts/ensure-apt.sh $(APT_FIRMWARE)

firmware: $(STAMP) firmware-deps
	@if [ -f firmware/Makefile ]; then $(MAKE) -C firmware PYTHON=$(abspath $(PY)); fi

demo: $(STAMP)
	$(DAQ) demo --out runs/demo

test: $(STAMP) firmware
	$(PY) -m pytest -q -n 2

test-all: $(STAMP) firmware
	$(PY) -m pytest -q -m ''

BENCHES := $(filter-out bench/benchlib.py bench/summary.py,$(wildcard bench/*.py))

# every benchmark checks its result: a wrong result fails `make bench` (exit 1)
bench: $(STAMP)
	$(PY) -m pip install -q -e '.[test,bench]'
	@set -e; for b in $(BENCHES); do echo "== $$b"; $(PY) $$b; done

# the same, and a missed goal fails too (exit 2); every benchmark runs, then the failures are named
bench-check: $(STAMP)
	$(PY) -m pip install -q -e '.[test,bench]'
	@failed=""; for b in $(BENCHES); do echo "== $$b"; $(PY) $$b --check || failed="$$failed $$b"; done; \
	if [ -n "$$failed" ]; then echo "bench-check failed:$$failed"; exit 1; fi

# The documentation site: strict build (broken links or anchors fail), then a check that the
# command-line reference lists every command.
docs: $(STAMP)
	$(PY) -m pip install -q -e '.[docs]'
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site
	$(PY) scripts/check_cli_docs.py site/reference/cli/index.html

clean:
	rm -rf $(VENV) firmware/build .pytest_cache site
