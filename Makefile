# Everything a new machine needs: `make demo` and `make test` install into .venv first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: install demo test bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

install: $(VENV)/.installed

demo: install
	$(PY) -m mjfault.demo --out runs

test: install
	$(PY) -m pytest -q

bench: install
	$(VENV)/bin/mjfault bench flexible-link-paper --out benchmarks/results

clean:
	rm -rf runs build dist *.egg-info
