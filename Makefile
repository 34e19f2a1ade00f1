# Two commands do all the set-up (see README.md):
#   make test     create .venv if missing, install the package with its test extras, run pytest
#   make report   the same set-up, then the main job: render the default scene with CVCTS and the
#                 shadow-map baseline, score both against Embree, write everything to reports/
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
SCENE ?= scenes/dragon_plane.toml
REPORT_DIR ?= reports/dragon_plane
# Extra overrides for `make report`, e.g. SET="--set cvcts.cascade_resolution=256"
SET ?=

.PHONY: test report system-deps clean

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

report: $(STAMP)
	$(PY) -m cvcts_eval compare $(SCENE) --out $(REPORT_DIR) $(SET)

# libEGL and a driver (Mesa's llvmpipe on a machine without a GPU, or NVIDIA's EGL driver).
system-deps:
	@if ldconfig -p | grep -q 'libEGL\.so\.1 ' && ldconfig -p | grep -qE 'libEGL_(mesa|nvidia)\.so\.0 ' \
	    && { ldconfig -p | grep -q 'libEGL_nvidia' || ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 \
	         || ls /usr/lib/*/libgallium*.so >/dev/null 2>&1; }; then :; else \
	  echo "libEGL or Mesa's drivers are missing. Install them with:"; \
	  echo "  apt-get update && apt-get install -y $(APT_PACKAGES)"; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "running it (root):"; apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(APT_PACKAGES); \
	  else exit 1; fi; \
	fi
	@$(PYTHON) -c 'import venv, ensurepip' 2>/dev/null || test -x $(PY) || { \
	  echo "Python's venv module is missing. Install it with:"; \
	  echo "  apt-get update && apt-get install -y python3-venv"; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "running it (root):"; apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q python3-venv; \
	  else exit 1; fi; }

$(STAMP): pyproject.toml | system-deps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis build dist *.egg-info
