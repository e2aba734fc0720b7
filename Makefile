# Two entry points: `make reproduce` (the paper's examples in MuJoCo: plots, table, videos
# under results/) and `make test`. Each builds the virtual environment it needs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv reproduce test lint bench clean lock

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

reproduce: $(STAMP)
	MUJOCO_GL=egl $(BIN)/fuzzyctl reproduce --out results

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q
	$(BIN)/ruff check fuzzyctl tests experiments benchmarks

lint: $(STAMP)
	$(BIN)/ruff check fuzzyctl tests experiments benchmarks

bench: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python benchmarks/bench.py

lock: $(STAMP)
	$(BIN)/pip freeze --exclude-editable | grep -v '^fuzzyctl' > requirements.lock

clean:
	rm -rf $(VENV)
