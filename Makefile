# Two commands for a newcomer: `make demo` and `make test` (`make test-fast`: the one-minute tier). Each creates .venv when needed.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat requirements.txt setup.py | md5sum | cut -c1-12)
# The second environment: Ubuntu 24.04's Python stack (Python 3.12, numpy 1.26.4, scipy 1.11.4, ...).
VENV312 := .venv312
PY312 := $(VENV312)/bin/python
PYTHON312 ?= env PYENV_VERSION=3.12.1 python3.12
STAMP312 := $(VENV312)/.installed-$(shell cat requirements-ubuntu2404.txt setup.py | md5sum | cut -c1-12)

# DDS stays on this machine; each make run gets its own domain and log folder.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell shuf -i 1-100 -n 1)
export ROS_LOG_DIR ?= $(shell mktemp -d /tmp/limu_roslog.XXXXXX)
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export MPLBACKEND := Agg
export OPENBLAS_NUM_THREADS ?= 1
# pytest-xdist workers: one per core, at most 4; a test file stays on one worker (its module
# fixtures are built once). Each worker joins DDS on its own domain (test/conftest.py).
TEST_WORKERS ?= $(shell n=$$(nproc); echo $$(( n < 4 ? n : 4 )))
PYTEST := -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) --dist loadfile

DEMO_OUT ?= out/demo

.PHONY: setup test test-fast demo bench clean setup312 test312

setup: $(STAMP)

$(STAMP): requirements.txt setup.py
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@# compile the numba kernels once (15-30 s) so that a node does not pay it at start-up
	$(PY) -m limu_damping.cli.precompile
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

# Everything (what .ci/run calls). Tiers: docs/testing.md.
test: $(STAMP)
	$(PY) $(PYTEST) test

# The developer's loop: no ROS processes or DDS, nothing over ~5 s (lint included).
test-fast: $(STAMP)
	$(PY) $(PYTEST) -m "not live and not slow" test

setup312: $(STAMP312)

$(STAMP312): requirements-ubuntu2404.txt setup.py
	test -x $(PY312) || $(PYTHON312) -m venv $(VENV312)
	@# Ubuntu 24.04's pip (python3-pip 24.0)
	$(PY312) -m pip install -q pip==24.0
	$(PY312) -m pip install -q -r requirements-ubuntu2404.txt
	$(PY312) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY312) -m limu_damping.cli.precompile
	rm -f $(VENV312)/.installed-*
	touch $(STAMP312)

# The fast tier on Ubuntu 24.04's stack (.ci/run runs it after `make test`).
test312: $(STAMP312)
	$(PY312) $(PYTEST) -m "not live and not slow" test

demo: $(STAMP)
	$(PY) -m limu_damping.cli.demo --out $(DEMO_OUT) --overwrite

bench: $(STAMP)
	for b in bench/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf build install log out .pytest_cache
