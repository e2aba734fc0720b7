# Two entry points: `make reproduce` (the paper's examples in MuJoCo: plots, table, videos
# under results/) and `make test`. Each builds the virtual environment it needs:
# `reproduce` the runtime lock only (what `pip install fuzzyctl` needs to run), `test` the
# runtime lock and the dev lock (pytest, ruff, python-control and scipy for the benchmarks
# and the LQR example, dask for distributed sweeps, Gymnasium for fuzzyctl.envs.gym).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
RUFF_PATHS := fuzzyctl tests experiments benchmarks examples

.PHONY: venv dev reproduce test test-newest lint bench clean lock

# The runtime lock pins setuptools too (dm_control needs it), so the editable install
# builds offline with it (--no-build-isolation).
$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

$(DEV_STAMP): $(STAMP) requirements-dev.lock
	$(BIN)/pip install --quiet -r requirements.lock -r requirements-dev.lock
	touch $(DEV_STAMP)

venv: $(STAMP)

dev: $(DEV_STAMP)

reproduce: $(STAMP)
	MUJOCO_GL=egl $(BIN)/fuzzyctl reproduce --out results

# The warm-up compiles numba's kernels on every core first (skipped when already warm).
test: $(DEV_STAMP)
	MUJOCO_GL=egl $(BIN)/python -m fuzzyctl.studies.warmup --engines analytic,compiled,callback
	MUJOCO_GL=egl $(BIN)/python -m pytest -q
	$(BIN)/ruff check $(RUFF_PATHS)

# The other end of pyproject's ranges: the newest versions they allow, in a throwaway venv
# (needs the index). The locks' own tests are left out: they check the locked versions.
NEWEST := $(or $(TMPDIR),/tmp)/fuzzyctl-newest
test-newest:
	rm -rf $(NEWEST)
	$(PYTHON) -m venv $(NEWEST)
	$(NEWEST)/bin/pip install --quiet --upgrade pip
	$(NEWEST)/bin/pip install --quiet --upgrade --upgrade-strategy eager '.[dev]'
	$(NEWEST)/bin/pip check
	sort -f requirements.lock requirements-dev.lock | grep -v '^setuptools' > $(NEWEST)/locked.txt
	$(NEWEST)/bin/pip freeze --exclude-editable | grep -v -i '^fuzzyctl' | sort -f \
		> $(NEWEST)/newest.txt
	diff $(NEWEST)/locked.txt $(NEWEST)/newest.txt || true  # > lines: what is newer here
	MUJOCO_GL=egl $(NEWEST)/bin/python -m pytest -q -p no:cacheprovider \
		tests/test_examples.py tests/test_packaging.py -k 'not lock'

lint: $(DEV_STAMP)
	$(BIN)/ruff check $(RUFF_PATHS)

bench: $(DEV_STAMP)
	MUJOCO_GL=egl $(BIN)/python benchmarks/bench.py

# Rewrite both locks at the versions installed in .venv (after e.g. `pip install -U X`):
# requirements.lock is what pip resolves for `pip install .`, requirements-dev.lock what
# `.[dev]` adds to it, both constrained to the installed versions (needs the index).
lock: $(DEV_STAMP)
	$(BIN)/pip freeze --all --exclude-editable | grep -v -i -e '^fuzzyctl' -e '^pip==' \
		> $(VENV)/lock-constraints.txt
	$(BIN)/pip install --quiet --dry-run --ignore-installed -c $(VENV)/lock-constraints.txt \
		--report $(VENV)/lock-runtime.json .
	$(BIN)/pip install --quiet --dry-run --ignore-installed -c $(VENV)/lock-constraints.txt \
		--report $(VENV)/lock-dev.json '.[dev]'
	$(BIN)/python -c "$$LOCK_SPLIT" $(VENV)/lock-runtime.json $(VENV)/lock-dev.json

define LOCK_SPLIT
import json, re, sys
def pins(report):
    found = {}
    for item in json.load(open(report))["install"]:
        name, version = item["metadata"]["name"], item["metadata"]["version"]
        if name != "fuzzyctl":
            found[re.sub(r"[-_.]+", "-", name).lower()] = f"{name}=={version}\n"
    return found
runtime, dev = pins(sys.argv[1]), pins(sys.argv[2])
for path, lines in (("requirements.lock", runtime.values()),
                    ("requirements-dev.lock", [v for k, v in dev.items() if k not in runtime])):
    open(path, "w").writelines(sorted(lines, key=str.lower))
    print(f"{path}: {len(lines)} packages")
endef
export LOCK_SPLIT

clean:
	rm -rf $(VENV)
