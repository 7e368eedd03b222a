# `make setup` is idempotent: it reinstalls only when pyproject.toml or requirements.lock changed, and then
# installs exactly the lock's versions (pip constraints), so results re-run with the packages they were made with.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock

.PHONY: setup lock test test-fast demo bench models clean

setup: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c $(LOCK) -e '.[dev,ray]'
	touch $(STAMP)

# Re-resolve the lock from pyproject.toml's ranges in a scratch venv (then `make setup` installs it).
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --disable-pip-version-check -e '.[dev,ray]'
	{ sed -n '1,/^[^#]/{/^#/p}' $(LOCK); .venv-lock/bin/python -m pip freeze --exclude-editable | sed 's/^torch==\(.*\)+cpu$$/torch==\1/'; } > $(LOCK).new
	mv $(LOCK).new $(LOCK) && rm -rf .venv-lock

# Every test, the 20 slowest timed (CI runs this), three at a time: most of them wait on processes and the
# bus rather than compute. loadgroup keeps the tests of one xdist_group on one worker, one after another:
# the `dlo up --realtime` stacks are such a group (two of them at once want more than two cores at real-time
# priority and starve every other test's processes: seen, an estimator not ready after 60 s). test-fast
# leaves out the `slow` and `stack` ones while editing.
test: setup
	$(PY) -m pytest -q -n 3 --dist loadgroup --durations=20

test-fast: setup
	$(PY) -m pytest -q -m "not slow and not stack"

demo: setup
	$(VENV)/bin/dlo demo

bench: setup
	$(PY) -m bench

models: setup
	$(VENV)/bin/dlo models build

clean:
	rm -rf $(VENV) .venv-lock .pytest_cache
