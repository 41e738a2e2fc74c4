# Two commands set everything up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV ?= .venv
# A CPU build of torch that this machine has on disk; override elsewhere, e.g.
#   make test TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu"
TORCH_SPEC ?= torch==2.13.0
MUJOCO_GL ?= egl
export MUJOCO_GL
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-fast bench system-deps clean

# Debian GL libraries for headless MuJoCo rendering (EGL via Mesa, OSMesa as fallback).
# Installed only when missing and only where we are root with apt-get.
system-deps:
	@if ! ldconfig -p | grep -q libEGL_mesa || ! ldconfig -p | grep -q libOSMesa; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing GL libraries for headless rendering"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null) \
	      || echo "warning: GL libraries not installed; rendering tests will be skipped"; \
	  else echo "warning: no root/apt-get: install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 for rendering"; fi; \
	fi

$(STAMP): pyproject.toml
	$(MAKE) system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_SPEC)
	$(PY) -m pip install -q -e ".[dev,sweep]"
	touch $(STAMP)

# The suite plus every docstring example of the package (doctests).
TEST_PATHS := tests hacx_torchrl envs --doctest-modules
test: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -ra $(TEST_PATHS)

test-fast: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -ra -m "not learning" $(TEST_PATHS)

# A short HACx demo (~3 minutes on 2 cores): 3-level HACx on the point four rooms; the
# folder is the demo's own and is replaced on each `make run`.
RUN_DIR ?= runs/make_run
run: $(STAMP)
	rm -rf $(RUN_DIR)
	OMP_NUM_THREADS=1 $(PY) recipes/four_rooms.py --walker point --method hacx --levels 3 --episodes 150 \
	  --batch-size 256 --eval-every 25 --test-episodes 20 --out $(RUN_DIR) --plot
	@echo "CSV: $(RUN_DIR)/log.csv  plot: $(RUN_DIR)/learning_curves.png"

bench: $(STAMP)
	$(PY) benchmarks/env_step.py
	$(PY) benchmarks/collector_throughput.py
	$(PY) benchmarks/update_throughput.py

clean:
	rm -rf $(VENV) *.egg-info
