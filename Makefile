# The two things a new user runs (see README): `make demo` and `make test`.
.PHONY: setup demo test test-fast bench

setup:
	bash tools/setup.sh

demo: setup
	.venv/bin/scan2sim demo --out demo

test: setup
	.venv/bin/python -m pytest -q
	.venv-blender/bin/python -m pytest -q -m blender tests

test-fast: setup
	HYPOTHESIS_PROFILE=dev .venv/bin/python -m pytest -q -m "not slow"

bench: setup
	.venv/bin/python bench/run_all.py
