# liptorch — two commands on a fresh machine: `make demo` and `make test`.
#
#   make install      .venv with exactly the versions in requirements.lock (hash-checked), then
#                     liptorch itself (editable, no dependencies), then the native kernel
#   make demo         the shipped ICT face speaking, end to end (installs first if needed)
#   make test         the import layers (lint-imports), the docs (strict), then the whole test suite
#                     (what CI runs, via .ci/run)
#   make test-fast    the suite without the pipeline tests (-m "not slow"): under a minute on 2 cores
#   make docs         the MkDocs site (docs/, mkdocs.yml) built with --strict into build/site
#   make test-stress  the suite under load: two CPU hogs keep both cores busy, random order
#                     (pytest-randomly), three seeds, one run after another
#   make test-latest  .venv-latest with the newest release of every dependency, and the suite there
#   make lock         regenerate requirements.lock from pyproject.toml (run test-latest first)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
LATEST ?= .venv-latest
# torch is pinned to its CPU build (a plain `torch` resolves to a multi-gigabyte CUDA build).
# The lock pins torch==$(TORCH_LOCAL); where that wheel is not on a local find-links path, point
# pip at PyTorch's CPU index, e.g. make PIP_ARGS="--extra-index-url https://download.pytorch.org/whl/cpu"
TORCH_VERSION ?= 2.13.0
TORCH_LOCAL   ?= $(TORCH_VERSION)+cpu
PIP_ARGS ?=
FIND_LINKS := $(if $(wildcard /opt/wheels),--find-links /opt/wheels)
STAMP  := $(VENV)/.installed
PIP    := $(PY) -m pip --disable-pip-version-check

.PHONY: install demo docs test test-fast test-stress test-latest lock clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --require-hashes --no-deps -r requirements.lock $(PIP_ARGS)
	$(PIP) install --quiet --no-deps --no-build-isolation -e .
	$(PY) .ci/lockcheck.py --sync requirements.lock
	-$(PY) -m liptorch.animation.build  # builds the native animation kernel; without a C compiler PyTorch is used
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/liptorch demo -o renders/demo.mp4

# --strict: a broken link or anchor, a page outside the nav, an API reference (::: name) that does
# not resolve fails the build.  The API pages are read from the source (griffe), not imported.
SITE ?= build/site
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir $(SITE)

test: $(STAMP) docs
	$(VENV)/bin/lint-imports  # the stages import downward only (pyproject.toml)
	$(PY) -m pytest -q -n 2 --dist loadgroup -p no:randomly tests  # loadgroup: one Ray runtime (test_stimuli_ray); fixed order: a failure reruns as it was

# The suite under load and in random order: two busy-looping processes (started here, killed by
# pid when the target ends, however it ends) keep both cores busy while the whole suite runs once
# per seed, in the order pytest-randomly draws from it.  A failure names its seed: rerun it with
# make test-stress STRESS_SEEDS=N.  STRESS_TESTS narrows it (e.g. to the stimuli modules).
STRESS_SEEDS ?= 1 2 3
STRESS_TESTS ?= tests
test-stress: $(STAMP)
	$(VENV)/bin/lint-imports
	@hogs=""; for i in 1 2; do $(PY) -c "while True: pass" & hogs="$$hogs $$!"; done; \
	trap 'kill $$hogs 2>/dev/null' EXIT INT TERM; echo "test-stress: CPU hogs $$hogs"; \
	for seed in $(STRESS_SEEDS); do \
	  echo "test-stress: seed $$seed"; \
	  $(PY) -m pytest -q -n 2 --dist loadgroup -p randomly -p no:cacheprovider \
	      --randomly-seed=$$seed $(STRESS_TESTS) || { echo "test-stress: seed $$seed failed"; exit 1; }; \
	done; echo "test-stress: $(words $(STRESS_SEEDS)) seeds passed"

# Everything but the pipeline tests (@pytest.mark.slow: whole commands and pipelines end to end).
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadgroup -p no:randomly -m "not slow" tests

# The newest release of every dependency (torch stays the CPU build), the whole suite there.
test-latest:
	test -x $(LATEST)/bin/python || $(PYTHON) -m venv $(LATEST)
	echo "torch==$(TORCH_LOCAL)" > $(LATEST)/torch-constraint.txt
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager \
	    -c $(LATEST)/torch-constraint.txt $(PIP_ARGS) -e ".[test,ray,docs]"
	$(LATEST)/bin/python .ci/lockcheck.py --diff requirements.lock
	$(LATEST)/bin/lint-imports
	$(LATEST)/bin/python -m pytest -q -n 2 --dist loadgroup tests

# Regenerate the lock with uv (kept in its own tool venv, so .venv holds only the lock). uv keeps
# the pins already in the lock unless told: LOCK_ARGS=--upgrade (the default) takes the newest
# releases, the ones `make test-latest` has just tested; LOCK_ARGS= keeps the old pins.
LOCK_ARGS ?= --upgrade
lock:
	test -x .venv-tools/bin/uv || ($(PYTHON) -m venv .venv-tools && .venv-tools/bin/python -m pip install --quiet uv)
	echo "torch==$(TORCH_LOCAL)" > .venv-tools/torch-constraint.txt
	.venv-tools/bin/uv pip compile pyproject.toml --extra test --extra ray --extra docs --generate-hashes \
	    --python-version 3.11 --annotation-style line \
	    $(FIND_LINKS) -c .venv-tools/torch-constraint.txt $(LOCK_ARGS) -o requirements.lock
	@echo "requirements.lock regenerated; run make install && make test, then commit it"

clean:
	rm -rf $(VENV) $(LATEST) .venv-tools build *.egg-info
