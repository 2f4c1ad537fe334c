# colorglove: every target that needs the environment depends on `setup`,
# so `make demo` and `make test` each work on a fresh Debian machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
CLI := $(VENV)/bin/colorglove
STAMP := $(VENV)/.colorglove-installed
PRESET ?= default
ARTIFACTS ?= artifacts
# One thread per library: torch-free, but faiss, OpenBLAS, numba and llvmpipe
# each start their own pools and starve each other on 2 cores.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export NUMBA_NUM_THREADS ?= 1
export LP_NUM_THREADS ?= 0
export PYOPENGL_PLATFORM ?= osmesa
export MPLBACKEND ?= Agg
export MUJOCO_GL ?= osmesa

.PHONY: setup system-deps peer-setup demo build-database test test-fast bench bench-small lint clean

setup: system-deps $(STAMP)

# Debian's libosmesa6 (offscreen OpenGL), poppler-utils and python3-venv, installed when missing.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libOSMesa.so'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libosmesa6 (offscreen rendering)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6 >/dev/null; \
	  else \
	    echo "libOSMesa is missing: install it with 'sudo apt-get install libosmesa6' (offscreen rendering needs it)"; exit 1; \
	  fi; \
	fi
	@# The live outputs' tests: a virtual X server and key presses for the --show window, a browser for the viewer;
	@# libX11 and libXext (MIT-SHM), which pygame's SDL2 loads for the window (xdotool brings them too).
	@if ! command -v Xvfb >/dev/null || ! command -v xdotool >/dev/null || ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing xvfb, xdotool and chromium (tests of the live window and the browser viewer)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq xvfb xdotool chromium libx11-6 libxext6 >/dev/null; \
	  else \
	    echo "xvfb, xdotool or chromium is missing: the live window and viewer tests will be skipped"; \
	  fi; \
	fi
	@# poppler-utils: pdftoppm, with which the tests check the glove guide PDF's scale bar.
	@if ! command -v pdftoppm >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing poppler-utils (pdftoppm)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq poppler-utils >/dev/null; \
	  else \
	    echo "pdftoppm is missing (the guide test is skipped): sudo apt-get install poppler-utils"; \
	  fi; \
	fi
	@if ! $(PYTHON) -c 'import ensurepip, venv' 2>/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing python3-venv"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null; \
	  else \
	    echo "Python's venv module is missing: install it with 'sudo apt-get install python3-venv'"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[build,dev,stream,apps,gui]'
	@# A GUI OpenCV for the --show window test, beside the environment (its cv2 would replace the
	@# headless one the runtime uses): tests/apps/test_live.py puts this folder first on the PYTHONPATH.
	$(PY) -m pip install -q --upgrade --no-deps --target $(VENV)/gui-cv2 \
	  "opencv-python==$$($(PY) -c 'import importlib.metadata as m; print(m.version("opencv-python-headless"))')"
	@# pyrender 0.1.45 pins PyOpenGL 3.1.0, which has no OSMesa context creation; 3.1.10 works.
	$(PY) -m pip install -q 'PyOpenGL==3.1.10' 2>&1 | grep -v 'dependency conflicts\|pyrender 0.1.45 requires' || true
	@$(PY) -c 'import OpenGL; assert OpenGL.__version__ == "3.1.10", OpenGL.__version__'
	@touch $(STAMP)

# The bench's peer, MediaPipe Hands, in an environment of its own (it needs numpy < 2 and
# protobuf < 5); its wheel carries the Hands models, so nothing is downloaded when it runs.
# A failed install does not stop the bench: its peer section then reports why.
PEER_VENV := .venv-peer
PEER_STAMP := $(PEER_VENV)/.peer-installed
peer-setup: $(PEER_STAMP)

$(PEER_STAMP):
	@( test -x $(PEER_VENV)/bin/python || $(PYTHON) -m venv $(PEER_VENV) ) \
	  && $(PEER_VENV)/bin/python -m pip install -q 'mediapipe==0.10.21' && touch $(PEER_STAMP) \
	  || echo "peer-setup: could not install mediapipe==0.10.21 into $(PEER_VENV); the bench's peer section will say so"

# The small embedded preset end to end: glove, poses, database, codes,
# a synthetic clip tracked against its ground truth.
demo: setup
	$(CLI) demo --out out/demo

# Every pipeline stage in order; each skips work whose output is current.
build-database: setup
	$(CLI) build-database --config $(PRESET) --artifacts $(ARTIFACTS)

# Test processes: one per core, at most two (each builds the tiny session database itself, so
# more would mostly repeat that build); whole files go to one process, so a module's fixtures
# (the quick bench) are built once. One core, or `make test TEST_WORKERS=1`: a single process.
TEST_WORKERS ?= $(shell $(PYTHON) -c 'import os; print(min(2, len(os.sched_getaffinity(0))))')
test: setup
	$(PY) -m pytest -q $(if $(filter-out 0 1,$(TEST_WORKERS)),-n $(TEST_WORKERS) --dist loadfile)

# Everything but the tests that build a database or render video (marked `slow`): under a minute.
test-fast: setup
	$(PY) -m pytest -q -m "not slow" $(if $(filter-out 0 1,$(TEST_WORKERS)),-n $(TEST_WORKERS) --dist loadfile)

# The benchmark report of the default preset (long: builds the full database).
bench: setup peer-setup
	$(CLI) bench --config $(PRESET) --artifacts $(ARTIFACTS) --out bench-out/$(PRESET)

bench-small: setup peer-setup
	$(CLI) bench --config small --quick --artifacts artifacts/small --out bench-out/small

lint: setup
	$(VENV)/bin/ruff check .

clean:
	rm -rf out bench-out .pytest_cache
	find $(ARTIFACTS) -mindepth 1 ! -name README.md -delete 2>/dev/null || true
