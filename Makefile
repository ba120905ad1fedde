# Two entry points for a fresh machine: `make run` (the main job) and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: run test bench clean clean-cache

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

run: $(BIN)/.installed
	$(BIN)/hsim reproduce

# two pytest workers (one per core of the CI machine); a file's tests share one worker (module fixtures)
test: $(BIN)/.installed
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

clean:
	rm -rf $(VENV) build *.egg-info

# numba's on-disk cache is invalidated per source file only: after editing a kernel that others
# call (e.g. hsim/valve.py), clear it so no stale machine code is reused
clean-cache:
	find hsim certify -name '*.nbi' -delete -o -name '*.nbc' -delete
