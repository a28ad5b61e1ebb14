# DPTracker-ROS developer entry points.
#   make setup   create/refresh .venv with what the node and the demo need (idempotent; seconds when nothing changed);
#                missing Debian packages are installed when run as root (tools/install_system_packages.sh)
#   make test    setup with the development tools (requirements-dev.txt) and chromium, ruff (config in ruff.toml),
#                then pytest inside a private network namespace
#   make demo    setup, then the night-flight demo through ROS 2 (VIDEO=clip BOX=x,y,w,h for your own)
#                CONSOLE=1 also starts the web console on 127.0.0.1:$(CONSOLE_PORT) and prints its URL;
#                FOLLOW=1 flies the closed-loop demo: a camera that turns as dptracker-follow-target commands
# PYTEST_ARGS is passed to pytest, e.g.  make test PYTEST_ARGS="-k dds -x"; TEST_WORKERS=N parallel
# pytest-xdist workers (default 2; a file's tests stay on one worker, each worker on its own DDS domain;
# files with slow tests are handed out first: test/conftest.py)

PYTHON ?= python3.11
VENV   ?= .venv
PYTEST_ARGS ?=
TEST_WORKERS ?= 2

VIDEO ?=
BOX ?=
CONSOLE ?=
FOLLOW ?=
CONSOLE_PORT ?= 8642

# Python keeps the bytecode of what it imports in the venv, also where the environment says not to
# (PYTHONDONTWRITEBYTECODE=1): pip installs without compiling, so otherwise every process (each node
# and tool a test or the demo starts) compiles torch's modules again, 3-4 s a start on a 2-core CPU.
export PYTHONDONTWRITEBYTECODE :=

.PHONY: setup setup-dev test demo check-prereqs clean

check-prereqs:
	@tools/install_system_packages.sh --check --browser $(PYTHON)

setup:
	@PYTHON=$(PYTHON) VENV=$(abspath $(VENV)) tools/setup_venv.sh

setup-dev:
	@PYTHON=$(PYTHON) VENV=$(abspath $(VENV)) DEV=1 tools/setup_venv.sh

test: setup-dev
	$(VENV)/bin/ruff check .
	tools/netns_run.sh $(VENV)/bin/python -m pytest test -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

demo: setup
	$(if $(CONSOLE),$(PYTHON) tools/hold_port.py 127.0.0.1:$(CONSOLE_PORT) 3 --) tools/netns_run.sh \
	    $(VENV)/bin/dptracker-demo $(if $(VIDEO),--video "$(VIDEO)" --box "$(BOX)") $(if $(FOLLOW),--follow) $(if $(CONSOLE),--console --console-fd 3)

clean:
	rm -rf build install log
