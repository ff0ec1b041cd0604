# make demo: the main job (evolve, compile, simulate, compare, report) on embedded defaults.
# make test: every test (pytest and cargo test).
# Both create .venv (Python 3.10) and build the Rust extension when missing.

VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.neuroblimp-installed
NATIVE := backends/cpu/.native-built
RUST_SOURCES := Cargo.toml Cargo.lock $(shell find backends/cpu/kernel backends/cpu/bindings -name '*.rs' -o -name Cargo.toml 2>/dev/null)

.PHONY: demo test test-python test-rust lint fmt venv native clean

demo: venv native
	$(PY) -m neuroblimp.cli demo --out out --force

test: test-rust test-python

test-python: venv native
	$(PY) -m pytest

test-rust:
	cargo test --workspace --exclude neuroblimp-native --release

lint: venv native
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports
	$(PY) -m mypy.stubtest backends.cpu._native
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets -- -D warnings

fmt: venv
	$(VENV)/bin/ruff check --fix .
	cargo fmt --all

venv: $(STAMP)

$(STAMP): pyproject.toml scripts/bootstrap.sh
	bash scripts/bootstrap.sh
	touch $(NATIVE)

# Rebuild the extension in place when the Rust sources change after the first install.
native: $(NATIVE)

$(NATIVE): $(RUST_SOURCES) | $(STAMP)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH $(VENV)/bin/maturin develop --release --quiet
	touch $(NATIVE)

clean:
	rm -rf $(VENV) target out $(NATIVE) backends/cpu/_native*.so
