# Two entry points that work on a fresh clone with nothing installed: each creates the
# virtual environment (.venv) when it is missing, installs mdfilm into it, then runs.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.mdfilm-installed

.PHONY: demo test test-slow bench clean

# pip's whole output goes to $(INSTALL_LOG), printed only when the install fails, so that
# `make demo` and `make test` show the run and the tests.
INSTALL_LOG := $(VENV)/install.log

$(STAMP): pyproject.toml
	@echo "make: installing mdfilm into $(VENV) (pip's output: $(INSTALL_LOG))"
	@python3 -m venv $(VENV)
	@{ $(VENV)/bin/pip install --upgrade pip && $(VENV)/bin/pip install -e ".[test]"; } \
		> $(INSTALL_LOG) 2>&1 || { cat $(INSTALL_LOG) >&2; \
		echo "make: pip install failed (its output above, kept in $(INSTALL_LOG))" >&2; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)  ## run the quickstart indentation and analyse it (runs/quickstart/)
	$(VENV)/bin/mdfilm run examples/quickstart.toml --out runs/quickstart --overwrite
	$(VENV)/bin/mdfilm analyze runs/quickstart

test: $(STAMP)  ## the default test suite (what CI runs)
	$(PY) -m pytest

test-slow: $(STAMP)  ## the long physics runs as well
	$(PY) -m pytest -m "slow or not slow"

bench: $(STAMP)
	$(VENV)/bin/mdfilm bench

clean:
	rm -rf $(VENV) runs
