# Two commands do all the set-up (see README.md):
#   make test     create .venv if missing, install the package with its test extras, run pytest
#   make report   the same set-up, then the main job: sweep both methods' defaults, CVCTS's thesis
#                 preset and each default's resolution (about 1 to 64 MB) on the default scene
#                 (the `quick` grid: 9 points at 360x360, one frame each; about a minute on 2 CPU
#                 cores), score every point against Embree, and build the accuracy-versus-cost
#                 report; its last line says what to open (reports/dragon_plane/index.html)
#   make report SET="--set render.width=256"   the same with extra overrides for every point: its
#                 sweep and report go to folders of their own (named by a hash of SET), so its
#                 records join no later report
#   make report FULL=1   the thesis's grids and cvcts-vs-csm at full size and protocol (a GPU's job)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
APT_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
SCENE ?= scenes/dragon_plane.toml
# Extra overrides for every point of `make report`, e.g. SET="--set render.width=256". A sweep
# folder holds one set of overrides: with SET, the sweep and the report get a suffix of their own,
# -set-<the first 8 hex digits of SET's sha256>, so such records join no later plain report.
SET ?=
SET_TAG := $(if $(strip $(SET)),-set-$(shell printf '%s' '$(subst ','\'',$(strip $(SET)))' | sha256sum | cut -c1-8))
REPORT_DIR ?= reports/dragon_plane$(SET_TAG)
SWEEP_DIR ?= reports/sweeps/dragon_plane
FULL ?=
# The quick sweep leaves out CVCTS's voxel truth (the split of its error into the voxels' part and
# the tracer's: about 30 s more at 3 x 2048^3 on 2 cores; reports/accuracy/ has it). QUICK_FLAGS=
# puts it back.
QUICK_FLAGS ?= --no-voxel-truth
# pip quiet: errors only (-qq; warnings such as an unreachable extra index, one per package, and
# running as root are not shown), no version check
PIP := PIP_ROOT_USER_ACTION=ignore $(PY) -m pip install -qq --disable-pip-version-check
GRIDS := thesis-count thesis-defaults thesis-size thesis-resolution thesis-vertices \
         thesis-texture-size cvcts-vs-csm

.PHONY: test report system-deps clean

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

report: $(STAMP)
# A sweep exits 1 when a point failed (it is recorded, and the report shows it): go on.
ifeq ($(FULL),)
	$(PY) -m cvcts_eval sweep $(SCENE) --grid quick --quick --out $(SWEEP_DIR)/quick$(SET_TAG) \
	  $(QUICK_FLAGS) $(SET) || [ $$? -eq 1 ]
else
	@for grid in $(GRIDS); do \
	  $(PY) -m cvcts_eval sweep $(SCENE) --grid $$grid --out $(SWEEP_DIR)/$$grid$(SET_TAG) $(SET); \
	  rc=$$?; [ $$rc -le 1 ] || exit $$rc; \
	done
endif
	$(PY) -m cvcts_eval report $(if $(FULL),$(addsuffix $(SET_TAG),$(addprefix $(SWEEP_DIR)/,$(GRIDS))),$(SWEEP_DIR)/quick$(SET_TAG)) \
	  --out $(REPORT_DIR)
	@echo "Done: open $(REPORT_DIR)/index.html   (in a browser: file://$(abspath $(REPORT_DIR))/index.html)"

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
	@echo "Installing cvcts_eval and its test extras into $(VENV) (pip, errors only)"
	@$(PIP) --upgrade pip
	@$(PIP) -e '.[test]'
	@touch $(STAMP)

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis build dist *.egg-info
