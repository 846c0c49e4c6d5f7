# The two commands of the README. `make repro` installs and runs the whole pipeline;
# `make test` installs the test tools, then runs ruff and the test suite.
PYTHON ?= python3

.PHONY: install install-dev repro test test-fast bench report cartpole

install:
	$(PYTHON) -m pip install -q -e .

install-dev:
	$(PYTHON) -m pip install -q -e '.[dev]'

repro: install  # pull what the bundled remote holds, then run what is out of date, each stage timed
	DVC_NO_ANALYTICS=1 dvc pull --allow-missing
	DVC_NO_ANALYTICS=1 $(PYTHON) -m ktrl.stage_times metrics/repro_times -- dvc repro

test: install-dev  # the whole suite, the 20 slowest tests listed at the end
	$(PYTHON) -m ruff check src stages tests
	$(PYTHON) -m pytest -q --durations=20 tests

test-fast: install-dev  # everything but the tests that run DVC stages in a copy of the repository
	$(PYTHON) -m ruff check src stages tests
	$(PYTHON) -m pytest -q -m "not slow" tests

bench: install
	$(PYTHON) -m ktrl.benchmark

report: install  # the report stage (forced: it also reads metrics/experiments/), then docs/results.md and the docs blocks
	DVC_NO_ANALYTICS=1 dvc repro --force --single-item report
	$(PYTHON) -m ktrl.report results
	$(PYTHON) -m ktrl.report pages

cartpole: install  # the vector-state experiment as a named DVC experiment (about 2 minutes)
	DVC_NO_ANALYTICS=1 dvc exp run -n cartpole $$($(PYTHON) -m ktrl.presets cartpole)
