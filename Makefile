# comap: two commands matter. `make demo` and `make test`; both create .venv themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PKGS   := common mesh mavlink_io gcs companion sitl_mock experiments deploy
OUT    ?= out

.PHONY: demo test lint typecheck unit bench experiment clean venv fuzz soak

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m deploy.demo --out $(OUT)/demo

lint: $(STAMP)
	$(VENV)/bin/ruff check $(PKGS) tests bench

typecheck: $(STAMP)
	$(VENV)/bin/mypy

# test files spread over one worker per core (up to 4); a file's tests stay together on one worker,
# so a module's fleet fixture is flown once. TEST_WORKERS=0 runs them all in this process.
TEST_WORKERS ?= auto
unit: $(STAMP)
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --maxprocesses 4 --dist loadfile

test: lint typecheck unit

# Seeded fuzzing of every hostile-input edge (docs/security.md): CLIs as bounded subprocesses, then
# MAVLink datagrams at a comap-sitl over 127.0.0.1; exit 1 on any crash, hang or silent mock. ~20-40 min.
FUZZ_ARGS ?= --scenarios 400 --semantic 200 --plans 200 --profiles 100 --datagrams 40000 --extreme-datagrams 10000 --messages 20000 --link-messages 5000
fuzz: $(STAMP)
	$(PY) -u tests/fuzz_inputs.py $(FUZZ_ARGS) --json $(OUT)/fuzz.json

soak: fuzz

bench: $(STAMP)
	$(PY) -m bench.run --out docs/BENCHMARKS.md

# The paper's experiments, regenerating docs/EXPERIMENTS.md (Table 1, then safe flight): ~10-20 min.
experiment: $(STAMP)
	$(VENV)/bin/comap-sim table1 --seeds 8 --jobs 2 --output docs/EXPERIMENTS.md
	$(VENV)/bin/comap-sim safety --scenarios 20 --jobs 2 --output docs/EXPERIMENTS.md

# Adversarial scenarios by family, flown and judged (docs/EXPERIMENTS.md "Soak"; docs/simulator.md).
soak: $(STAMP)
	$(VENV)/bin/comap-sim soak --scenarios 500 --jobs 2 --output docs/EXPERIMENTS.md

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
