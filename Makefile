# nimbus — set-up and everyday targets. `make demo` and `make test` work on a fresh Debian 12 machine
# (as root, or a user with sudo): both install the Debian packages that are missing first.

DEB_PACKAGES := libopenvdb-dev libopenvdb-tools libboost-dev libtbb-dev libimath-dev \
                libopenimageio-dev openimageio-tools \
                libclang-dev clang pkg-config g++ fonts-dejavu-core \
                time
CARGO ?= cargo
OUT ?= out

.PHONY: deps build demo test fuzz bench clean

## deps: install the Debian packages nimbus builds and tests against (only those missing)
deps:
	@missing=""; for p in $(DEB_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  if [ "$$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust with rustup first"; exit 1; }

## build: release build of the library and the `nimbus` binary
build: deps
	$(CARGO) build --release

## demo: build, then run the main job on the bundled default scene (writes out/bunny_deep.exr too)
demo: build
	@mkdir -p $(OUT)
	./target/release/nimbus demo --out $(OUT)

## test: the whole test suite (unit, integration, OpenVDB cross-checks)
test: deps
	$(CARGO) test --release --lib --bins --tests --examples
	$(CARGO) test --release --doc
	$(CARGO) check --release --lib --no-default-features

## fuzz: the fuzz tests of tests/fuzz.rs with 50 000 cases per input (make test runs 2 000)
fuzz: deps
	NIMBUS_FUZZ_CASES=$${NIMBUS_FUZZ_CASES:-50000} $(CARGO) test --release --test fuzz -- --nocapture

## bench: measured figures for docs/BENCHMARKS.md (nimbus against OpenVDB in the same run);
## NIMBUS_BENCH_QUICK=1 runs the whole-process file rows once on small sizes
bench: build
	$(CARGO) bench
	benches/cli_vs_openvdb.sh
	$(CARGO) build --release --example exr_compare
	benches/surface_vs_vdb_render.sh
	benches/fog_equal_error.sh
	$(CARGO) run --release --example ngon_triangulation
	benches/mesh2ls_ngons_vs_vdb_tool.sh

clean:
	$(CARGO) clean
	rm -rf $(OUT)
