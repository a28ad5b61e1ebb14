# DPTracker-ROS developer entry points.
#   make setup   create/refresh .venv (idempotent; seconds when nothing changed)
#   make test    setup, ruff (config in ruff.toml), then pytest inside a private network namespace
#   make demo    setup, then the night-flight demo through ROS 2 (VIDEO=clip BOX=x,y,w,h for your own)
# PYTEST_ARGS is passed to pytest, e.g.  make test PYTEST_ARGS="-k dds -x"

PYTHON ?= python3.11
VENV   ?= .venv
PYTEST_ARGS ?=

VIDEO ?=
BOX ?=

.PHONY: setup test demo check-prereqs clean

check-prereqs:
	@tools/check_prereqs.sh $(PYTHON)

setup:
	@PYTHON=$(PYTHON) VENV=$(abspath $(VENV)) tools/setup_venv.sh

test: setup
	$(VENV)/bin/ruff check .
	tools/netns_run.sh $(VENV)/bin/python -m pytest test -q $(PYTEST_ARGS)

demo: setup
	tools/netns_run.sh $(VENV)/bin/dptracker-demo $(if $(VIDEO),--video "$(VIDEO)" --box "$(BOX)")

clean:
	rm -rf build install log
