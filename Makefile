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

# Dr.Jit's LLVM backend needs libLLVM >= 16; Debian 12 ships 14/15 by default. The search is
# synth.render.backend.find_libllvm (standard library only, so it runs before the venv exists):
# with one found, nothing is installed and apt is never called. Without one, apt-get installs
# libllvm19 as root or with passwordless sudo; otherwise (or when apt fails, e.g. offline) a
# message says what to do and make goes on: Mitsuba then falls back to scalar_spectral (~10x slower).
FIND_LLVM := PYTHONPATH=. $(PYTHON) -c "from synth.render.backend import find_libllvm; p = find_libllvm(); print(p or ''); raise SystemExit(0 if p else 1)"
llvm:
	@if lib=$$($(FIND_LLVM) 2>/dev/null); then \
	  echo "libLLVM >= 16 found: $$lib"; \
	else \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; \
	  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then SUDO="sudo"; \
	  else \
	    echo "no libLLVM >= 16 found and not root (no passwordless sudo): install it with"; \
	    echo "  sudo apt-get install libllvm19   (or set DRJIT_LIBLLVM_PATH to a libLLVM >= 16)"; \
	    echo "continuing: Mitsuba falls back to scalar_spectral, about 10x slower"; \
	    exit 0; \
	  fi; \
	  echo "installing libllvm19 (apt)"; \
	  if ! { $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libllvm19; }; then \
	    echo "apt-get could not install libllvm19 (offline?); continuing with scalar_spectral (about 10x slower)"; \
	  fi; \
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

# the suite runs in TEST_WORKERS processes (pytest-xdist), each test file in one of them (its
# module fixtures are built once); TEST_WORKERS=0 runs it in this process
TEST_WORKERS ?= 2
test: setup
	$(VENV)/bin/ruff check synth tests
	$(PY) -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

bench: setup
	$(PY) -m synth.bench --out bench/results

mutants: setup
	$(PY) tests/mutants.py

clean:
	rm -rf out bench/results .pytest_cache
