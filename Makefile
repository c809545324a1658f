# Set-up and everyday commands. Needs only python3 and make: everything else
# goes into a virtual environment in .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv build demo test test-unit bench bench-quick clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

build: $(STAMP)
	$(BIN)/quad-fmu build --out build

demo: $(STAMP)
	$(BIN)/quad-fmu simulate --scenario vcca2015-fig3 --out out/vcca2015-fig3
	@echo "The paper's Fig. 3, through the two FMUs: out/vcca2015-fig3/outputs.png"

test: $(STAMP)
	$(BIN)/python -m pytest

test-unit: $(STAMP)
	$(BIN)/python -m pytest -m "not integration"

bench: $(STAMP)
	$(BIN)/quad-fmu bench --out out/bench

bench-quick: $(STAMP)
	$(BIN)/quad-fmu bench --quick --out out/bench

clean:
	rm -rf build out .pytest_cache
