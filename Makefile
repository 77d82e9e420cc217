# One-command set-up: `make demo` and `make test` install everything they need into .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-installed
EXT_STAMP := $(VENV)/.ext-built
RUST_SOURCES := $(shell find rust -name '*.rs') rust/Cargo.toml Cargo.toml Cargo.lock

.PHONY: install browser test demo cards bench lint clean

install: $(EXT_STAMP) browser

# Debian's Chromium for the browser test of the interactive views (tests/test_view.py):
# installed when missing where we are root and have apt-get; otherwise a note (that test
# then skips), never a failed install.
browser:
	@if command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
			apt-get install -y -qq --no-install-recommends chromium >/dev/null) \
		|| echo "note: apt-get could not install chromium; the browser test will skip"; \
	else \
		echo "note: chromium not found (install Debian's chromium as root for the browser test)"; \
	fi

# Third-party packages (torch is large: installed once, skipped while the stamp is fresh).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade "pip>=24"
	# The dependency list lives in pyproject.toml only: every extra, one per line.
	$(PY) -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]; \
		print("\n".join(p["dependencies"] + sum(p["optional-dependencies"].values(), [])))' \
		> $(VENV)/requirements.txt
	$(PIP) install --quiet -r $(VENV)/requirements.txt
	touch $@

# The compiled extension, rebuilt when Rust sources change.
$(EXT_STAMP): $(STAMP) $(RUST_SOURCES) pyproject.toml
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --quiet
	cargo build --release --features cli --bin tensegrity-gen
	touch $@

test: install
	cargo test --release --features cli --quiet
	# the stubs must match the compiled module (names, signatures, defaults)
	$(PY) -m mypy.stubtest tensegrity_rs._core --ignore-disjoint-bases
	$(PY) -m pytest -q

demo: install
	$(PY) -m tensegrity_rs.demo

# Robot cards of three robots (minutes each on 2 cores) and their side-by-side page.
CARDS := runs/cards
cards: install
	mkdir -p $(CARDS)
	$(PY) -m tensegrity_rs.cli card --structure six-bar --out $(CARDS)/six-bar
	$(PY) -m tensegrity_rs.cli card --structure tests/data/robots/three_prism.json \
		--out $(CARDS)/three-prism
	$(PY) -m tensegrity_rs.cli card --structure prism:4 --out $(CARDS)/prism-4
	$(PY) -m tensegrity_rs.card compare $(CARDS)/six-bar $(CARDS)/three-prism \
		$(CARDS)/prism-4 --out docs/robots.md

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
