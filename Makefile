# usm-dyn developer entry points. The README's quickstart is `make demo` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install demo lint test docs urdf bench example baremetal embedded-tools codegen gallery clean

install: $(STAMP)

# Reinstall when the dependency list changes; the package itself is editable.
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,docs]'
	@touch $(STAMP)

# The passive robot (10 s), then thesis-motion with AIDC (100 s; about 2 min).
demo: install
	$(VENV)/bin/usm simulate passive --t-final 10 --save out/passive.npz --plot out
	$(VENV)/bin/usm simulate thesis-motion --controller aidc --save out/thesis-motion-aidc.npz --plot out

# Formatting, then pyflakes, pycodestyle and import order (ruff; configured in pyproject.toml).
# `$(VENV)/bin/ruff format .` applies the formatting.
lint: install
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .

# Lint first, so CI enforces it.
test: lint
	$(PY) -m pytest

# The documentation site (docs/, Sphinx) into build/docs/html: the API reference and the CLI's
# from the code, the gallery's scripts executed (their figures drawn here), warnings as errors;
# then the built site's links and anchors, and Chromium's rendering of it (docs/test_site.py).
docs: install
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs build/docs/html
	USM_DYN_SITE=$(CURDIR)/build/docs/html $(PY) -m pytest -q -n 0 -p no:cacheprovider docs/test_site.py

# Regenerate the committed URDF files from their generator (the source of truth).
urdf: install
	$(VENV)/bin/usm urdf --out urdf

# Writes benchmarks/results.md (about 5 min; `--quick` skips the 100 s runs).
bench: install
	$(PY) -m benchmarks

# The embedded example: generate the C sources, build the harness with
# -std=c99 -Wall -Wextra -Werror -pedantic, and check it against reference data.
example: install
	$(MAKE) -C codegen/example USM=$(CURDIR)/$(VENV)/bin/usm

# The bare-metal example: the generated AIDC step (qp, 100 Hz) in a fixed-rate loop on a Cortex-M7
# under QEMU, checked against the host build of the same step (codegen/example/baremetal).
baremetal: install embedded-tools
	$(MAKE) -C codegen/example/baremetal PYTHON=$(CURDIR)/$(PY)

# Debian's Cortex-M toolchain, newlib and QEMU, for the bare-metal example and its test (as root;
# .ci/run runs it, as it installs Chromium).
EMBEDDED_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
embedded-tools:
	@if ! command -v arm-none-eabi-gcc >/dev/null || ! command -v qemu-system-arm >/dev/null; then \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get install -y -q --no-install-recommends $(EMBEDDED_PACKAGES) >/dev/null 2>&1 \
	    || { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends $(EMBEDDED_PACKAGES) >/dev/null; }; \
	fi

# Generated C sources of the thesis variant for an embedded project.
codegen: install
	$(VENV)/bin/usm codegen --variant thesis --out build/codegen

# The README gallery (about 2 min; the screenshots need Chromium: apt-get install chromium):
# the passive figure, and the viewer's pictures of thesis-motion and thesis-valve runs.
gallery: install
	$(VENV)/bin/usm simulate passive --quiet --save out/gallery/passive.npz --plot docs/gallery
	$(VENV)/bin/usm simulate thesis-motion --controller aidc --backend compiled --quiet --save out/gallery/thesis-motion.npz
	$(VENV)/bin/usm view out/gallery/thesis-motion.npz --screenshot docs/gallery/viewer-thesis-motion.png --at 14
	$(VENV)/bin/usm simulate thesis-valve --controller ic --t-final 30 --quiet --save out/gallery/thesis-valve.npz
	$(VENV)/bin/usm view out/gallery/thesis-valve.npz --html out/gallery/thesis-valve.html \
		--screenshot docs/gallery/viewer-thesis-valve.png --at 28

clean:
	rm -rf $(VENV) out .pytest_cache build *.egg-info codegen/example/build codegen/example/baremetal/build
	rm -rf docs/api docs/auto_examples docs/cli.md docs/sg_execution_times.rst
