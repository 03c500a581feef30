# The README's two commands: `make run` (the main job) and `make test`.
# Each creates the virtual environment and builds the FMU when needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.stamp-install
SCENARIO ?= scenarios/paper_scenario1.toml

.PHONY: run test bench fmu clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

fmu: $(STAMP)
	$(BIN)/quadcosim fmu build

run: fmu
	$(BIN)/quadcosim run $(SCENARIO)

test: fmu
	$(BIN)/python -m pytest -q

bench: fmu
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build fmu/build results
