# Glossy Planes: every target sets up what it needs on a fresh Debian machine.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
SYSPKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libllvm19 libxkbcommon0 libsm6 libxi6 \
           libxxf86vm1 libxfixes3 libxrender1
# The Blender releases the extension is tested on (tools/stock_blender.py has their Pythons).
MATRIX  := 4.5.17 5.0.1 5.2.3 5.3.1

.PHONY: all sysdeps venv package test test-matrix mutate demo bench clean

all: test

# Mesa EGL for Blender's gpu module in background mode, LLVM 19 for Mitsuba's llvm variants.
sysdeps:
	@if ! dpkg -s $(SYSPKGS) >/dev/null 2>&1; then \
	  echo "installing Debian packages (Mesa EGL, libllvm19)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(SYSPKGS) >/dev/null; \
	fi

$(STAMP): requirements.txt
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements.txt
	touch $(STAMP)

venv: sysdeps $(STAMP)

# One zip per platform (linux-x64, windows-x64, macos-arm64), each with the locked wheels
# for CPython 3.11 and 3.13, downloaded into wheels/ and checked against wheels.lock.json.
package: venv
	$(VPY) tools/package.py build --out dist

test: venv
	$(VPY) -m pytest -q tests

# The linux-x64 zip installed into a venv holding only each release's bpy wheel.
test-matrix: venv
	GLOSSY_PLANES_BPY="$(MATRIX)" $(VPY) -m pytest -q tests/test_extension_install.py

# Deliberate bugs, one at a time in a temporary copy: the tests must catch every one.
mutate: venv
	$(VPY) tools/mutate.py

demo: venv
	$(VPY) tools/cli.py demo --out demo_out

bench: venv
	$(VPY) tools/bench.py --out bench_out --docs docs/benchmarks.md

clean:
	rm -rf dist build demo_out bench_out
