# The two set-up commands of the README: `make demo` and `make test`.
# Each bootstraps the virtual environment at .venv/ on first use.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
SNAKE := $(VENV)/bin/snake

.PHONY: demo test bench venv clean

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[sim,dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(SNAKE) demo

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q tests

clean:
	rm -rf $(VENV) build *.egg-info
