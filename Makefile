# The two quick-start commands (see README.md):
#   make quickstart   set up, render recipes/quickstart.yaml, validate it, draw a contact sheet
#   make test         set up, run the test suite
PY ?= python3
export PY
OUT ?= out/quickstart

.PHONY: setup quickstart test bench assets

setup:
	@bash tools/setup.sh

quickstart: setup
	$(PY) -m lightlab render recipes/quickstart.yaml --out $(OUT)
	$(PY) -m lightlab validate $(OUT)
	$(PY) -m lightlab show $(OUT) --out $(OUT)/contact_sheet.png

test: setup
	$(PY) -m pytest -q -p no:cacheprovider

bench: setup
	$(PY) tools/bench_render.py
	$(PY) tools/bench_sweep.py
	$(PY) tools/bench_eval.py
	$(PY) tools/bench_models.py

assets:
	$(PY) tools/build_assets.py
