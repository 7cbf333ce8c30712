# Thin wrapper over CMake. `make demo` and `make test` are the README's two commands.
BUILD      ?= build
ASAN_BUILD ?= build-asan
FUZZ_BUILD ?= build-fuzz
JOBS       ?= $(shell nproc)
FUZZ_SECONDS ?= 60
MOLDCELL   := $(BUILD)/app/moldcell
DEMO_OUT   ?= out/demo
DEMO_FORCE ?=

.PHONY: deps configure build demo test test-release test-sanitize test-fuzz clean

deps:
	./scripts/install-deps

configure: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release

build: configure
	cmake --build $(BUILD) -j$(JOBS)

# The main job on the bundled example: `moldcell run` inspects the damaged trefoil (a hole, flipped
# faces, a duplicate face), repairs it, plans its mold, slices the four printed parts, writes the
# casting sheet and prints the parts on two simulated printers. A second `make demo` reuses every
# finished stage; `make demo DEMO_FORCE=--force` recomputes them.
demo: build
	$(MOLDCELL) run examples/models/trefoil_damaged.stl --repair -o $(DEMO_OUT) $(DEMO_FORCE)
	@echo "demo outputs in $(DEMO_OUT)/: open $(DEMO_OUT)/index.html (casting sheet: $(DEMO_OUT)/sheet/casting_sheet.html)"

test: test-release test-sanitize test-fuzz

test-release: build
	ctest --test-dir $(BUILD) --output-on-failure -j2 --timeout 1800

# The readers, validation, repair and the broken-file corpus (through the CLI) under ASan +
# UBSan: core and its subcommands only, at -O1 (instrumented CGAL and OpenVDB at -O3 cost twice
# the compile time).
test-sanitize: deps
	cmake -S . -B $(ASAN_BUILD) -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -DNDEBUG" \
	  -DMOLDCELL_SANITIZE=ON -DMOLDCELL_BENCH=OFF \
	  -DMOLDCELL_MODULES=core -DMOLDCELL_TEST_MODULES=core
	cmake --build $(ASAN_BUILD) -j$(JOBS) --target moldcell core_tests
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  $(ASAN_BUILD)/tests/core/core_tests "~[slow]"

# A short libFuzzer run over the mesh readers, seeded with the broken-file corpus.
test-fuzz: deps
	CC=clang CXX=clang++ cmake -S . -B $(FUZZ_BUILD) -DCMAKE_BUILD_TYPE=Release -DMOLDCELL_FUZZ=ON \
	  -DMOLDCELL_TESTS=OFF -DMOLDCELL_BENCH=OFF
	cmake --build $(FUZZ_BUILD) -j$(JOBS) --target fuzz_mesh_readers
	mkdir -p $(FUZZ_BUILD)/corpus
	$(FUZZ_BUILD)/fuzz/fuzz_mesh_readers -max_total_time=$(FUZZ_SECONDS) -rss_limit_mb=2048 -max_len=65536 \
	  -print_final_stats=1 -artifact_prefix=$(FUZZ_BUILD)/ $(FUZZ_BUILD)/corpus fuzz/seeds ../shared/models/bad

clean:
	rm -rf $(BUILD) $(ASAN_BUILD) $(FUZZ_BUILD) out
