# The two commands the README opens with:  `make demo`  and  `make test`.
#
# `make test` runs the whole suite under every Python in PY_VERSIONS, each in its own virtual
# environment with that interpreter's pins (pyproject.toml): Python 3.11 with numpy 1.26 and bpy
# 5.0.1 (Blender 4.2 LTS to 5.0), Python 3.13 with numpy 2 and bpy 5.2 (Blender 5.1 to 5.3).
# One of them only:  make test PY_VERSIONS=3.11
PY_VERSIONS ?= 3.11 3.13
VENV   := .venv
PY     := $(VENV)/bin/python
NPM    ?= npm
NODE_STAMP := node_modules/.installed

# The virtual environment of a Python version: .venv for 3.11 (demo, bench, extension), .venv313 ...
venv = $(if $(filter 3.11,$(1)),.venv,.venv$(subst .,,$(1)))
# The interpreter of a version: pythonX.Y when it runs (pyenv's shim of a non-global version does
# not), else pyenv's newest X.Y.
find_python = $(shell python$(1) -c '' 2>/dev/null && echo python$(1) || { \
    v=$$(pyenv versions --bare 2>/dev/null | grep -E '^$(subst .,\.,$(1))\.[0-9]+$$' | tail -n 1); \
    test -n "$$v" && echo "$$(pyenv root)/versions/$$v/bin/python$(1)"; })

.PHONY: demo test install bench extension clean chromium cloudcompare consumers

.venv/.installed:    PYV := 3.11
.venv313/.installed: PYV := 3.13
.venv/.installed .venv313/.installed: pyproject.toml
	@test -x $(@D)/bin/python || { py="$(call find_python,$(PYV))"; \
	  test -n "$$py" || { echo "Python $(PYV) not found (pyenv install $(PYV)), or run only the others: make test PY_VERSIONS=..." >&2; exit 1; }; \
	  $$py -m venv $(@D); }
	$(@D)/bin/python -m pip install --quiet --upgrade pip
	$(@D)/bin/python -m pip install --quiet -e '.[dev,blender]'
	@touch $@

# IFC consumers the tests load the files with (web-ifc), pinned in package-lock.json
$(NODE_STAMP): package.json package-lock.json
	$(NPM) ci --no-audit --no-fund --loglevel=error
	@touch $(NODE_STAMP)

consumers: $(NODE_STAMP)

install: $(foreach v,$(PY_VERSIONS),$(call venv,$(v))/.installed) $(NODE_STAMP)

demo: $(VENV)/.installed
	$(VENV)/bin/bridgetwin demo

test: install chromium cloudcompare
	@status=0; $(foreach v,$(PY_VERSIONS),echo "== Python $(v) ($(call venv,$(v)))"; \
	  $(call venv,$(v))/bin/python -m pytest -q || status=1;) exit $$status

bench: $(VENV)/.installed
	$(PY) scripts/bench.py

extension: $(VENV)/.installed
	$(PY) scripts/build_extension.py

# Debian's Chromium renders the fleet index in tests/test_fleet.py; installed when we are root (CI),
# else the test is skipped with a note.
chromium:
	@command -v chromium >/dev/null || { test "$$(id -u)" = 0 && apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } || \
	  echo "chromium is not installed: the fleet page test is skipped (apt-get install chromium)"

# Debian's CloudCompare is the peer the C2C tests compare against (tests/test_cloudcompare.py);
# installed when we are root (CI), else those tests are skipped with a note.
cloudcompare:
	@command -v CloudCompare >/dev/null || { test "$$(id -u)" = 0 && apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends cloudcompare; } || \
	  echo "CloudCompare is not installed: the C2C peer tests are skipped (apt-get install cloudcompare)"

clean:
	rm -rf $(VENV) .venv313 build dist *.egg-info node_modules
