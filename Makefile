# traydesign: set-up, tests, benchmarks and the report all go through one venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# exact versions of every package in the venv (what the committed report was built with)
LOCK := constraints.txt
LOCKVENV := .venv-lock

.PHONY: setup test bench report docs lock upgrade clean

setup: $(STAMP)

# pip -c pins every package the lock lists; a dependency pyproject.toml adds that the lock does
# not list yet is installed at its newest allowed version (run `make lock` to pin it)
$(STAMP): pyproject.toml setup.py $(LOCK)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c $(LOCK) -e '.[test]'
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/traydesign bench

report: setup
	$(BIN)/traydesign report --out reports

# docs/commands.md from the argparse parsers (tests/test_docs.py fails when it is out of date)
docs: setup
	$(BIN)/python -m traydesign.cli.docs --out docs/commands.md

# Rewrite the lock from a fresh venv: `make lock` keeps every pin that still fits pyproject.toml
# and pins what is new (and drops what is no longer needed); `make upgrade` re-resolves
# everything to the newest versions pyproject.toml allows.  Then `make setup` syncs .venv.
lock:
	$(MAKE) --no-print-directory _lock PINS='$(if $(wildcard $(LOCK)),-c $(LOCK))'

upgrade:
	$(MAKE) --no-print-directory _lock PINS=

_lock:
	rm -rf $(LOCKVENV)
	$(PY) -m venv $(LOCKVENV)
	$(LOCKVENV)/bin/python -m pip install --quiet --upgrade pip
	$(LOCKVENV)/bin/python -m pip install --quiet $(PINS) -e '.[test]'
	{ echo "# Exact versions for 'make setup' (pip -c). Regenerate: make lock (keep pins, add new"; \
	  echo "# dependencies) or make upgrade (newest allowed). Resolved on Python $$($(LOCKVENV)/bin/python -c 'import platform; print(platform.python_version(), platform.machine())')."; \
	  $(LOCKVENV)/bin/python -m pip freeze --exclude-editable; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf $(LOCKVENV)
	@echo "$(LOCK): $$(grep -vc '^#' $(LOCK)) pins; run 'make setup' to sync $(VENV)"

clean:
	rm -rf $(VENV) $(LOCKVENV) build *.egg-info
