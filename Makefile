# synth: two commands from a bare clone, `make demo` and `make test`; both set everything up.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_NUM ?= 4

.PHONY: setup llvm demo test test-fast bench mutants clean help

help:
	@echo "make demo   - set up (apt libllvm19, .venv, package) and generate out/demo with render_configs/default.yaml"
	@echo "make test   - set up and run the test suite"
	@echo "make bench  - set up and run the benchmarks (writes bench/results/bench.{md,json})"
	@echo "make mutants - plant each fault of tests/mutants.txt in a copy of the tree and run the tests that should catch it"

# Dr.Jit's LLVM backend needs libLLVM >= 16; Debian 12 ships 14/15 by default.
llvm:
	@if ! ls /usr/lib/*/libLLVM-19.so* /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/llvm-2[0-9]/lib/libLLVM*.so* >/dev/null 2>&1; then \
	  echo "installing libllvm19 (apt)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libllvm19; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test,train,ray]"
	@touch $(STAMP)

setup: llvm $(STAMP)

demo: setup
	rm -rf out/demo
	$(VENV)/bin/synth generate --config render_configs/default.yaml --num $(DEMO_NUM) --out out/demo

test: setup
	$(PY) -m pytest -q

bench: setup
	$(PY) -m synth.bench --out bench/results

mutants: setup
	$(PY) tests/mutants.py

clean:
	rm -rf out bench/results .pytest_cache
