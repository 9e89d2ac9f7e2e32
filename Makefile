# Everything a new machine needs: `make demo` and `make test` install into .venv first.
# The install takes the exact versions of requirements.lock (the tested set); `make lock`
# refreshes it from the ranges in pyproject.toml (which stay open for library users).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
LOCK := requirements.lock

.PHONY: install demo test chromium bench robustness lock clean

$(VENV)/.installed: pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --constraint $(LOCK) pip
	$(PY) -m pip install --quiet --constraint $(LOCK) -e '.[test]'
	@# the editable package's bytecode: where PYTHONDONTWRITEBYTECODE is set, Python would
	@# otherwise compile its ~60 modules at every start (~0.3 s of each `mjfault` command)
	$(PY) -m compileall -q mjfault
	touch $@

install: $(VENV)/.installed

demo: install
	$(PY) -m mjfault.demo --out runs

test: install chromium
	$(PY) -m pytest -q

# The viewer test (tests/test_viewer.py) screenshots a recording in headless Chromium: Debian's
# chromium, installed here where apt-get can (root on Debian); elsewhere that test skips and
# says why. Nothing else needs it.
chromium:
	@if command -v chromium >/dev/null 2>&1; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  export DEBIAN_FRONTEND=noninteractive; \
	  apt-get install -y -q chromium >/dev/null 2>&1 || \
	  { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1; } || true; \
	fi; \
	command -v chromium >/dev/null 2>&1 || \
	  echo "chromium could not be installed here: tests/test_viewer.py skips its screenshots"

bench: install
	$(VENV)/bin/mjfault bench flexible-link-paper --out benchmarks/results
	$(PY) benchmarks/flexible_link_peer.py flexible-link-paper --out benchmarks/results
	$(PY) benchmarks/plant_io_speed.py --out benchmarks/results

# The shipped robustness benchmark: first each system's thresholds, calibrated on 40 healthy runs
# of its design point (benchmarks/robustness/*.calibrate.toml -> mjfault/thresholds/<scenario>.json),
# then its sweeps (benchmarks/robustness/*.toml) into docs/robustness/<sweep>/: the table, its
# report and figures; a run that diverges (exit 1) or loses control (exit 4) is a row, not a failure.
robustness: install
	@for f in benchmarks/robustness/*.calibrate.toml; do n=$$(basename $$f .calibrate.toml); \
	  s=$$(sed -n 's/^scenario = "\(.*\)"/\1/p' $$f); \
	  $(VENV)/bin/mjfault calibrate $$f --out mjfault/thresholds/$$s.json --work build/calibration/$$n \
	    > /dev/null || exit $$?; echo "calibrated mjfault/thresholds/$$s.json"; done
	@for f in benchmarks/robustness/*.toml; do case $$f in *.calibrate.toml) continue;; esac; \
	  n=$$(basename $$f .toml); \
	  $(VENV)/bin/mjfault sweep $$f --out docs/robustness/$$n; rc=$$?; [ $$rc -le 1 ] || [ $$rc -eq 4 ] || exit $$rc; \
	  $(VENV)/bin/mjfault report docs/robustness/$$n || exit $$?; done

# Resolve the newest versions pyproject.toml allows in a throwaway venv and pin them.
lock:
	rm -rf build/lock-venv
	$(PYTHON) -m venv build/lock-venv
	build/lock-venv/bin/python -m pip install --quiet --upgrade pip
	build/lock-venv/bin/python -m pip install --quiet '.[test]'
	{ echo "# The tested set: exact versions for make install. Refresh: make lock"; \
	  echo "pip==$$(build/lock-venv/bin/python -m pip --version | cut -d' ' -f2)"; \
	  build/lock-venv/bin/python -m pip freeze --exclude mjfault; } > $(LOCK)
	rm -rf build/lock-venv

clean:
	rm -rf runs build dist *.egg-info
