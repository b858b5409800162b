# make run: start the console on the simulated arm.  make test: install what the tests need, run them all.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3

.PHONY: run test bench lint chromium clean mutate

# The C kernels (issue 20) are built by `pip install -e .`: a changed source rebuilds them.
KERNELS := controller/_kernel.c controller/_chain.c controller/_rnea.h hardware/sim/_kernel.c hardware/pyfloats.h hardware/chain.h hardware/sim/_aba.h server/ipc/_pack.c controller/_observer.h

$(VENV)/.run-installed: pyproject.toml $(KERNELS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -e .
	touch $@

# The tests also install the script client (client/, its own package; wpconsole does not depend on it).
$(VENV)/.dev-installed: pyproject.toml client/pyproject.toml $(KERNELS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -e '.[dev]'
	$(PY) -m pip install -q --disable-pip-version-check -e './client[data]'
	touch $(VENV)/.run-installed $@

run: $(VENV)/.run-installed
	$(VENV)/bin/wpconsole serve $(ARGS)

chromium:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

lint: $(VENV)/.dev-installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

# Two workers, one test file each at a time (a file's module fixtures and its tests' order stay together).
TEST_WORKERS ?= 2
test: $(VENV)/.dev-installed chromium lint
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

bench: $(VENV)/.dev-installed
	for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Mutation testing of the safety code (mutmut, niced, one worker; not part of `make test`): build/mutation/score.json.
mutate: $(VENV)/.dev-installed
	$(PY) tools/mutation_score.py $(MUTATE_ARGS)

clean:
	rm -rf $(VENV) build .pytest_cache .mypy_cache .ruff_cache
