# Two commands do all set-up on a fresh machine (see README):
#   make demo   - installs everything, then runs the quick experiment on the simulated cell
#   make test   - installs everything (plus headless Chromium for the UI tests), then runs the test suite
SHELL := /bin/bash
PYTHON ?= python
UV_VERSION := 0.13.14
VENV := .venv
LOCK := requirements.lock
PLUGINS := $(wildcard plugins/lerobot_*_dough)
UV := $(PYTHON) -m uv

.PHONY: setup browser demo test test-all lint lock

setup: $(VENV)/.synced

# requirements.lock pins every third-party package by version and hash (exported from uv's resolution); the
# package and its plug-in shims are then installed editable on top, without dependencies. --compile-bytecode
# writes the .pyc files once: where PYTHONDONTWRITEBYTECODE is set, every process would otherwise compile torch,
# LeRobot and the rest from source at each start (importing the trainer: 81 s -> 18 s on a loaded 2-core host).
$(VENV)/.synced: pyproject.toml $(LOCK) $(wildcard plugins/*/pyproject.toml)
	@$(UV) --version >/dev/null 2>&1 || $(PYTHON) -m pip install --quiet "uv==$(UV_VERSION)"
	$(UV) venv --allow-existing $(VENV)
	$(UV) pip sync --python $(VENV)/bin/python --compile-bytecode $(LOCK)
	$(UV) pip install --python $(VENV)/bin/python --no-deps -e . $(addprefix -e ,$(PLUGINS))
	@touch $@

# After changing dependencies in pyproject.toml: resolve again and re-export the lock. uv's own uv.lock is only
# an intermediate here (it records download locations; the exported lock keeps versions and hashes).
lock:
	$(UV) lock && $(UV) export --frozen --no-emit-workspace --no-header --format requirements-txt -o $(LOCK)
	rm -f uv.lock

# Debian's Chromium for the browser tests (no browser download from elsewhere is needed).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" != 0 ]; then echo "Chromium is missing: run 'sudo apt-get install chromium' once." >&2; exit 1; fi; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null; }

demo: setup
	$(VENV)/bin/lerobot-dough experiment --preset=quick

# Lint first (seconds): CI runs exactly this target.
test: setup browser lint
	$(VENV)/bin/python -m pytest -n 2 --dist=loadgroup

lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .
