# Quick start: `make demo` (set up everything, run the main job) and `make test` (set up
# everything, run every test and lint). Both work on a fresh clone.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.deps-stamp
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(BIN)):$(PATH)

.PHONY: setup build demo test test-rust test-python test-wheel wheel lint bench check-aarch64 clean

$(STAMP): requirements-dev.txt
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -r requirements-dev.txt
	touch $(STAMP)

setup: $(STAMP)

build: $(STAMP)
	$(BIN)/maturin develop --release -q

demo: build
	$(BIN)/python -m uvms_gym demo

lint: $(STAMP)
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings
	cargo clippy -p uvms-core --all-targets --no-default-features -- -D warnings
	RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps -q
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The core with and without its `parallel` feature (rayon); without it, the batch tests.
test-rust:
	cargo test -p uvms-core
	cargo test -p uvms-core --no-default-features --test batch --test allocation_free

test-python: build
	$(BIN)/python -m pytest -q

# An abi3 manylinux wheel in dist/, with the shipped policies and presets inside.
wheel: $(STAMP)
	$(BIN)/maturin build --release -q -o dist

# The wheel alone: a clean venv, no Rust toolchain on PATH, gym.make + check_env + a
# shipped policy (.ci/wheel_check.py).
test-wheel: wheel
	rm -rf .wheel-venv
	$(PY) -m venv .wheel-venv
	.wheel-venv/bin/python -m pip install -q $$(ls -t dist/uvms_gym-*.whl | head -1)
	cd .ci && env -i PATH=/nonexistent HOME="$$HOME" ../.wheel-venv/bin/python wheel_check.py

test: lint test-rust test-python test-wheel

bench:
	cargo bench -p uvms-core --bench dynamics

# The core and the binding type-check for aarch64 (the lanes' portable path). Not part of
# `make test`: it downloads the aarch64 standard library from rustup's servers.
check-aarch64:
	rustup target add aarch64-unknown-linux-gnu
	cargo check --target aarch64-unknown-linux-gnu -p uvms-core -p uvms-py

clean:
	rm -rf $(VENV) .wheel-venv dist target
