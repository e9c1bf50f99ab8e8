# fl-swarm: every target bootstraps what it needs (venv, pinned wheels, colcon build) and is
# idempotent: a second run only does what changed.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
VPY := $(VENV)/bin/python
PACKAGES := fl_swarm_msgs_py fl_swarm_agent fl_swarm_aggregator fl_swarm_sim whycode_localiser \
	fl_swarm_bringup
# Pure modules that mypy checks strictly (no rclpy, no nodes).
PURE_MODULES := $(shell find $(foreach p,$(PACKAGES),$(p)/$(p)) -name '*.py' -not -name '*_node.py' 2>/dev/null)
PACKAGE_SOURCES := $(shell find $(PACKAGES) -type f \
	-not -path '*/__pycache__/*' -not -path '*/test/*' -not -path '*.egg-info/*' -not -path '*/build/*' 2>/dev/null)
# The local CPU build of torch lies here; without it pip would pick a CUDA build.
FIND_LINKS := $(if $(wildcard /opt/wheels),--find-links /opt/wheels)
# Everything the project runs stays on this machine (see tests' isolation fixture too).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
ENV := source install/setup.bash &&

VENV_STAMP := $(VENV)/.installed
BUILD_STAMP := install/.built

.PHONY: help venv build run demo test lint typecheck pytest bench tables clean system-deps

help:
	@echo "make run    - train a simulated swarm and evaluate it (bootstraps everything)"
	@echo "make demo   - the shipped trained policy in the unseen arena (GIF + picture)"
	@echo "make test   - ruff, mypy and the whole pytest suite (bootstraps everything)"
	@echo "make bench  - benchmarks; results land in benchmarks/results/"
	@echo "make tables - regenerate the results tables in README.md and docs/ from those results"
	@echo "make build  - colcon build of the six packages into install/"
	@echo "make clean  - remove build/, install/, log/ (keeps .venv)"

$(VENV_STAMP): requirements.txt
	@echo "==> creating $(VENV) and installing pinned requirements"
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check $(FIND_LINKS) -r requirements.txt \
		2>&1 | grep -v 'is ignored: it is neither a file nor a directory'; test $${PIPESTATUS[0]} -eq 0
	touch $@

venv: $(VENV_STAMP)

$(BUILD_STAMP): $(VENV_STAMP) $(PACKAGE_SOURCES)
	@echo "==> colcon build"
	source $(VENV)/bin/activate && colcon --log-base log build --base-paths $(PACKAGES) \
		--event-handlers console_cohesion- summary- 2>&1 | grep -v '^$$' | tail -n 20; \
		test $${PIPESTATUS[0]} -eq 0
	touch $@

build: $(BUILD_STAMP)

lint: $(VENV_STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(VENV_STAMP)
	$(VENV)/bin/mypy $(PURE_MODULES)

# The lossy-link and radio tests shape their own veth links with tc and nftables; a clean
# machine lacks nft, and without it those tests skip. As root with apt, install it first.
system-deps:
	@if ! command -v nft >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "==> installing nftables (for the lossy-link tests)"; \
		apt-get install -y -qq --no-install-recommends nftables >/dev/null 2>&1 || \
		{ apt-get update -qq >/dev/null 2>&1 && \
		  apt-get install -y -qq --no-install-recommends nftables >/dev/null 2>&1; } || \
		echo "==> nftables not installed: the lossy-link and radio tests will skip (fail under .ci/run)"; \
	fi

pytest: $(BUILD_STAMP) system-deps
	$(ENV) $(VPY) -m pytest

test: lint typecheck pytest

FL_SWARM := install/fl_swarm_bringup/lib/fl_swarm_bringup/fl-swarm
RUN_NAME ?= make-run-$(shell date +%Y%m%d-%H%M%S)

run: $(BUILD_STAMP)
	$(ENV) $(FL_SWARM) train --config fl_swarm_bringup/config/make_run.yaml --name $(RUN_NAME) \
		--evaluate 50
	@echo "==> next: the policy that ships with fl-swarm, 4 robots at once in the unseen arena:"
	@echo "    make demo    (= $(FL_SWARM) demo; a GIF and a picture in runs/demo/)"

demo: $(BUILD_STAMP)
	$(ENV) $(FL_SWARM) demo

BENCH_STAMP := $(VENV)/.bench-installed

$(BENCH_STAMP): requirements-bench.txt $(VENV_STAMP)
	@echo "==> installing the benchmarks' own requirements"
	$(VPY) -m pip install --quiet --disable-pip-version-check $(FIND_LINKS) -r requirements-bench.txt \
		torch==2.13.0 2>&1 | grep -v 'is ignored: it is neither a file nor a directory'; \
		test $${PIPESTATUS[0]} -eq 0
	touch $@

bench: $(BUILD_STAMP) $(BENCH_STAMP)
	$(ENV) $(VPY) benchmarks/run_all.py

# Every results table in README.md and docs/*.md is made from benchmarks/results/ by this;
# tests/test_doc_tables.py fails when a committed table differs from what its files give.
tables: $(VENV_STAMP)
	$(VPY) benchmarks/tables.py

clean:
	rm -rf build install log
