# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.vbes-installed
export MUJOCO_GL ?= egl

.PHONY: demo test lint bench setup clean

$(STAMP): pyproject.toml zoo/pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/vbes demo

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests scripts
	$(VENV)/bin/ruff format --check src tests scripts

test: lint
	$(VENV)/bin/pytest

bench: $(STAMP)
	$(VENV)/bin/vbes bench sim

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
