# Every target builds .venv on first use (the project and all its extras), then reuses it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo gcs-demo scenario1 test test-quick bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all]'
	# MAVProxy for its integration test, beside the venv: its own dependencies (OpenCV
	# with GUI, VTK) would replace opencv-python-headless; it runs on the venv's packages.
	$(BIN)/python -m pip install --quiet --no-deps --target $(VENV)/mavproxy \
		MAVProxy==1.8.75 pynmeagps pyserial defusedxml
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/pida-scenario paper-approach --out out/demo

gcs-demo: $(STAMP)
	$(BIN)/pida-demo --out out/gcs-demo

scenario1: $(STAMP)
	$(BIN)/pida-scenario paper-steps

test: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

# The quick subset (about a minute): no vehicle processes, no long flights.
test-quick: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python -m bench

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info out
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
