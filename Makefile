# The README's two commands: `make run` (the main job) and `make test`.
# Each creates the virtual environment and builds the FMU when needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.stamp-install
SCENARIO ?= scenarios/paper_scenario1.toml
PIP    := $(BIN)/python -m pip --quiet --disable-pip-version-check
# pip quiet on success: no version notice, and not setuptools' note that an editable install (a
# meta path finder, which the package-dir mapping needs) prefers same-named folders of the
# working directory. Errors and other warnings still show.
QUIET_EDITABLE := ignore:Editable installation:UserWarning

.PHONY: run test bench fmu clean

$(STAMP): export PYTHONWARNINGS = $(QUIET_EDITABLE)
$(STAMP): pyproject.toml setup.py $(wildcard native/*.c native/*.h)
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install -e '.[test]'
	touch $(STAMP)

fmu: $(STAMP)
	$(BIN)/quadcosim fmu build

run: fmu
	$(BIN)/quadcosim run $(SCENARIO)

test: fmu
	$(BIN)/python -m pytest -q

bench: export PYTHONWARNINGS = $(QUIET_EDITABLE)
bench: fmu
	$(PIP) install -e '.[test,bench]'
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build fmu/build results
