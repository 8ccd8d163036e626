# fusion-svc — the two commands README starts with.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DURATION ?= 60
OUT ?= demo-out

.PHONY: demo test venv clean

$(BIN)/fusion-svc: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $@

venv: $(BIN)/fusion-svc

demo: venv
	$(BIN)/fusion-svc demo --duration $(DURATION) --out $(OUT)

test: venv
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
