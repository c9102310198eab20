# The two commands the README opens with:  `make demo`  and  `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

NPM    ?= npm
NODE_STAMP := node_modules/.installed

.PHONY: demo test install bench extension clean consumers

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,blender]'
	@touch $(STAMP)

# IFC consumers the tests load the files with (web-ifc), pinned in package-lock.json
$(NODE_STAMP): package.json package-lock.json
	$(NPM) ci --no-audit --no-fund --loglevel=error
	@touch $(NODE_STAMP)

consumers: $(NODE_STAMP)

install: $(STAMP) $(NODE_STAMP)

demo: $(STAMP)
	$(VENV)/bin/bridgetwin demo

test: $(STAMP) $(NODE_STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) scripts/bench.py

extension: $(STAMP)
	$(PY) scripts/build_extension.py

clean:
	rm -rf $(VENV) build dist *.egg-info node_modules
