# Two commands do all the set-up (see README.md):
#   make test     create .venv if missing, install the package with its test extras, run pytest
#   make report   the same set-up, then the main job: sweep CVCTS and the shadow-map baseline over
#                 a small grid of the default scene (reduced size, quick protocol), score every point
#                 against Embree, and build the accuracy-versus-cost report (reports/NAME/index.html)
#   make report FULL=1   the thesis's grids and cvcts-vs-csm at full size and protocol (a GPU's job)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
SCENE ?= scenes/dragon_plane.toml
REPORT_DIR ?= reports/dragon_plane
SWEEP_DIR ?= reports/sweeps/dragon_plane
# Extra overrides for every point of `make report`, e.g. SET="--set render.width=256"
SET ?=
FULL ?=
GRIDS := thesis-count thesis-defaults thesis-size thesis-resolution thesis-vertices \
         thesis-texture-size cvcts-vs-csm

.PHONY: test report system-deps clean

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

report: $(STAMP)
# A sweep exits 1 when a point failed (it is recorded, and the report shows it): go on.
ifeq ($(FULL),)
	$(PY) -m cvcts_eval sweep $(SCENE) --grid quick --quick --out $(SWEEP_DIR)/quick $(SET) \
	  || [ $$? -eq 1 ]
else
	@for grid in $(GRIDS); do \
	  $(PY) -m cvcts_eval sweep $(SCENE) --grid $$grid --out $(SWEEP_DIR)/$$grid $(SET); \
	  rc=$$?; [ $$rc -le 1 ] || exit $$rc; \
	done
endif
	$(PY) -m cvcts_eval report $(if $(FULL),$(addprefix $(SWEEP_DIR)/,$(GRIDS)),$(SWEEP_DIR)/quick) --out $(REPORT_DIR)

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
