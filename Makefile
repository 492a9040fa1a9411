# Glossy Planes: every target sets up what it needs on a fresh Debian machine.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
SYSDEPS := /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
VERSION := $(shell sed -n 's/^version *= *"\(.*\)"/\1/p' blender_manifest.toml)
export DRJIT_LIBLLVM_PATH ?= $(SYSDEPS)

.PHONY: all sysdeps venv package test mutate demo bench clean

all: test

# Mesa EGL for Blender's gpu module in background mode, LLVM 19 for Mitsuba's llvm variants.
sysdeps:
	@if [ ! -e $(SYSDEPS) ] || [ ! -e /usr/lib/x86_64-linux-gnu/libEGL_mesa.so.0 ]; then \
	  echo "installing Debian packages (Mesa EGL, libllvm19)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libllvm19 libxkbcommon0 libsm6 libxi6 \
	    libxxf86vm1 libxfixes3 libxrender1 >/dev/null; \
	fi

$(STAMP): requirements.txt
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	touch $(STAMP)

venv: sysdeps $(STAMP)

package: venv
	$(VPY) tools/package.py --out dist

test: venv
	$(VPY) -m pytest -q tests

# Deliberate bugs, one at a time in a temporary copy: the tests must catch every one.
mutate: venv
	$(VPY) tools/mutate.py

demo: venv
	$(VPY) tools/cli.py demo --out demo_out

bench: venv
	$(VPY) tools/bench.py --out bench_out

clean:
	rm -rf dist build demo_out bench_out
