# make demo: the main job (evolve, compile, simulate, compare, report) on embedded defaults;
#   it replaces out/ (--force): `neuroblimp demo` alone refuses a folder that holds anything.
# make test: every test (pytest and cargo test).
# make wheels: dist/, the maturin wheel of this machine and the pure-Python wheel of the Pi.
# make pi-check: the Pi install of hardware/README.md in an emulated Pi Zero (root, minutes).
# Both create .venv (Python 3.10) and build the Rust extension when missing.

VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.neuroblimp-installed
NATIVE := backends/cpu/.native-built
RUST_SOURCES := Cargo.toml Cargo.lock $(shell find backends/cpu/kernel backends/cpu/bindings -name '*.rs' -o -name Cargo.toml 2>/dev/null)

.PHONY: demo test test-python test-rust lint fmt venv native clean wheels pi-check

demo: venv native
	$(PY) -m neuroblimp.cli demo --out out --force

test: test-rust test-python

# pytest-xdist: one worker per core, a test file per worker (module fixtures built once);
# TEST_WORKERS=0 runs in this process, serially; the 20 slowest tests are listed at the end
# (the suite must stay under 10 minutes on 2 cores)
TEST_WORKERS ?= auto
test-python: venv native
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile --durations=20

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

# The maturin wheel (the Rust kernel, for this platform) and the pure-Python one (py3-none-any,
# no Rust: what the Pi Zero installs; scripts/pure_wheel.py), both into dist/.
wheels: venv
	$(VENV)/bin/maturin build --release --out dist --quiet
	$(PY) scripts/pure_wheel.py --out dist

# Debian armel userland under qemu-arm -cpu arm1176 (cached in .cache/pi-rootfs), the README's
# install verbatim, fly --sim with the watchdog, logs and costs beside this machine's
# (bench/pi_check.sh; out/pi-check/report.md).
pi-check: wheels
	bash bench/pi_check.sh

clean:
	rm -rf $(VENV) target out $(NATIVE) backends/cpu/_native*.so
