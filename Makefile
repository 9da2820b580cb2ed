# pfaco_ros: everything from a clean clone, no ROS install needed.
#   make demo   the main job on the embedded default world
#   make test   colcon build + colcon test + colcon test-result (non-zero on any failure)
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
# DDS discovery stays on this machine; each entry point has its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 61
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export VIRTUAL_ENV := $(CURDIR)/$(VENV)
export PYTHONNOUSERSITE := 1
COLCON_FLAGS :=

.PHONY: venv build test demo bench clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): requirements.txt | $(VENV)/bin/python
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -r requirements.txt
	touch $@

venv: $(STAMP)

build: $(STAMP)
	colcon build $(COLCON_FLAGS)

test: build
	rm -rf build/pfaco_ros/test_results
	colcon test $(COLCON_FLAGS) --event-handlers console_direct+ --return-code-on-test-failure
	colcon test-result --verbose

demo: build
	set +u && source install/setup.bash && set -u && bash scripts/demo.sh

clean:
	rm -rf build install log
