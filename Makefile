# fusion-svc — the two commands README starts with: `make demo`, `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DURATION ?= 80
OUT ?= demo-out

.PHONY: demo lint test venv clean

# The Kinect 360 binding (`freenect`) builds only where Debian's libfreenect-dev is installed
# (`.ci/run` installs it; Debian puts the header in /usr/include, other builds in
# /usr/include/libfreenect); elsewhere its tests skip, saying why.
$(BIN)/fusion-svc: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	@if [ -e /usr/include/libfreenect.h ] || [ -e /usr/include/libfreenect/libfreenect.h ]; then \
	  $(BIN)/pip install -q -e '.[test,kinect]'; \
	else \
	  echo "note: libfreenect-dev is not installed: no Kinect 360 binding, its tests will skip"; \
	  $(BIN)/pip install -q -e '.[test]'; \
	fi
	touch $@

venv: $(BIN)/fusion-svc

demo: venv
	$(BIN)/fusion-svc demo --duration $(DURATION) --out $(OUT)

# ruff (rules, format) and the import contracts: [tool.ruff], [tool.importlinter] in pyproject.toml
lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

test: lint
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
