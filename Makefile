# Two commands on a fresh machine: `make train` and `make test`. Each creates the local venv
# and installs jaxloco into it the first time (skipped once done), then runs. The venv is
# never activated: `make train ARGS="--resume runs/..."`, `make eval POLICY=...` or
# `.venv/bin/python train.py ...` run in it.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
ENV ?= h1_flat
ARGS ?=
# Test files run in this many processes (each file in one, so that its module-scoped
# compiled functions are shared): MJX compiles single-threaded, CI has 2 cores.
TEST_WORKERS ?= 2

.PHONY: train test eval bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

# --env only when ENV is given (make train ENV=h1_rough): a resume keeps its run's own env.
train: $(VENV)/.installed
	$(PY) train.py $(if $(filter command line,$(origin ENV)),--env $(ENV)) $(ARGS)

test: $(VENV)/.installed
	$(PY) -m pytest -q -p no:warnings -n $(TEST_WORKERS) --dist loadgroup tests

# make eval POLICY=runs/h1_flat-.../policy.npz (or the run directory): the task is the one
# the policy names, so a run of any task evaluates without ENV.
POLICY ?= policies/$(ENV).npz
eval: $(VENV)/.installed
	$(PY) eval.py --policy $(POLICY) $(ARGS)

bench: $(VENV)/.installed
	$(PY) bench/throughput.py --env $(ENV) $(ARGS)

clean:
	rm -rf $(VENV) *.egg-info
