# Two commands do all set-up on a fresh machine (see README):
#   make demo   - installs everything, then runs the quick experiment on the simulated cell
#   make test   - installs everything (plus headless Chromium for the UI tests), then runs the test suite
# Both install Debian's FFmpeg where it is missing (LeRobot's video decoder, torchcodec, loads its libraries).
SHELL := /bin/bash
PYTHON ?= python
UV_VERSION := 0.13.14
VENV := .venv
LOCK := requirements.lock
PLUGINS := $(wildcard plugins/lerobot_*_dough)
UV := $(PYTHON) -m uv

.PHONY: setup debian-packages browser demo test test-all lint lock

setup: $(VENV)/.synced debian-packages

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

# Debian packages, each named by the command it installs: FFmpeg for every target (torchcodec 0.11 loads FFmpeg
# 4-8's libraries; Debian 12 ships 5.1, 13 ships 7.1; without them every video decode logs a page of tracebacks
# and falls back to pyav, and lerobot-info fails), Chromium for the browser tests (no browser download from
# elsewhere). The missing ones are installed together, after one apt-get update.
DEBIAN_PACKAGES := ffmpeg $(if $(filter test browser,$(MAKECMDGOALS)),chromium)

debian-packages:
	@missing=""; for p in $(DEBIAN_PACKAGES); do command -v $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" != 0 ]; then echo "Missing Debian packages:$$missing: run 'sudo apt-get install$$missing' once." >&2; exit 1; fi; \
	  echo "installing Debian packages:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

browser: debian-packages

demo: setup
	$(VENV)/bin/lerobot-dough experiment --preset=quick

# Lint first (seconds): CI runs exactly this target.
test: setup browser lint
	$(VENV)/bin/python -m pytest -n 2 --dist=loadgroup

lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .
