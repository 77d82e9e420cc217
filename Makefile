# One-command set-up: `make demo` and `make test` install everything they need into .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-installed
EXT_STAMP := $(VENV)/.ext-built
RUST_SOURCES := $(shell find rust -name '*.rs') rust/Cargo.toml Cargo.toml Cargo.lock

.PHONY: install test demo bench lint clean

install: $(EXT_STAMP)

# Third-party packages (torch is large: installed once, skipped while the stamp is fresh).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade "pip>=24"
	$(PIP) install --quiet "torch>=2.3,<3" "numpy>=1.26,<3" "scipy>=1.11,<2" "polars>=1.0,<3" \
		"tqdm>=4.66,<5" "matplotlib>=3.8,<4" "pillow>=10,<13" "pytest>=8,<10" "ruff>=0.5,<1" \
		"nbclient>=0.10,<1" "nbformat>=5.9,<6" "ipykernel>=6.29,<8" "maturin>=1.5,<2"
	touch $@

# The compiled extension, rebuilt when Rust sources change.
$(EXT_STAMP): $(STAMP) $(RUST_SOURCES) pyproject.toml
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --quiet
	cargo build --release --features cli --bin tensegrity-gen
	touch $@

test: install
	cargo test --release --quiet
	$(PY) -m pytest -q

demo: install
	$(PY) -m tensegrity_rs.demo

bench: install
	$(PY) bench/fk.py
	$(PY) bench/datasets.py
	$(PY) bench/openings.py
	$(PY) bench/training.py

lint: install
	cargo fmt --all -- --check
	cargo clippy --all-features --all-targets -- -D warnings
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) target runs
