# RAPID — the two commands a newcomer runs are `make demo` and `make test`.
# Both run `make setup` first: a venv in .venv, the package and its pinned dependencies, and the
# Debian packages the off-screen renderer needs. Setup is idempotent and fast when already done.
# Optional Debian packages: Orocos KDL (python3-pykdl, the IK benchmark's baseline; setup links its
# binding into the venv, without it the baseline runs in Python) and Chromium with its driver (the
# console's browser tests; they are skipped without it).

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.rapid-installed
DEB_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
DEB_OPTIONAL := python3-pykdl chromium chromium-driver
SYSTEM_PY := /usr/lib/python3/dist-packages
# installed, not merely known to dpkg (a removed package keeps its config files and `dpkg -s` works)
DEB_INSTALLED = dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed"
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test lint format clean system-packages system-kdl console-screenshots

setup: system-packages $(STAMP) system-kdl

system-packages:
	@missing=""; for p in $(DEB_PACKAGES); do $(DEB_INSTALLED) || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	  else \
	    echo "warning: missing Debian packages:$$missing (run as root or install them; rendering needs them)"; \
	  fi; \
	fi
	@for p in $(DEB_OPTIONAL); do $(DEB_INSTALLED) && continue; \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing optional Debian package: $$p"; \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$p >/dev/null 2>&1 \
	      || (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$p) \
	      || echo "note: the optional Debian package $$p is not available"; \
	  fi; \
	done

# The Debian binding is built for CPython 3.11's stable ABI of this system: link it (only it, not the
# whole dist-packages) into the venv when the extension suffix matches.
system-kdl: $(STAMP)
	@so="$(SYSTEM_PY)/PyKDL$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')"; \
	site="$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["platlib"])')"; \
	if [ -f "$$so" ]; then ln -sf "$$so" "$$site/"; \
	elif [ ! -e "$$site/$$(basename $$so)" ]; then \
	  echo "note: no Orocos KDL binding for this Python; the IK benchmark's KDL baseline runs in Python"; fi

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip>=24"
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test,peers,agent,ros,logs,cluster]"
	$(BIN)/python -c "import rapid" && touch $(STAMP)

demo: setup
	$(BIN)/rapid demo

test: setup
	$(BIN)/ruff check src tests
	$(BIN)/python -m pytest -n 2 -q

lint: setup
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests

format: setup
	$(BIN)/ruff check --fix src tests
	$(BIN)/ruff format src tests

# The console's screenshots in docs/console.md, taken again by its browser tests.
console-screenshots: setup
	RAPID_CONSOLE_SCREENSHOTS=docs/console $(BIN)/python -m pytest -q tests/e2e/test_e2e_console_cockpit.py

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache .hypothesis
