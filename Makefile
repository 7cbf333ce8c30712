# Thin wrapper over CMake. `make demo` and `make test` are the README's two commands.
BUILD      ?= build
ASAN_BUILD ?= build-asan
FUZZ_BUILD ?= build-fuzz
JOBS       ?= $(shell nproc)
FUZZ_SECONDS ?= 60
MOLDCELL   := $(BUILD)/app/moldcell
DEMO_OUT   ?= out/demo

.PHONY: deps configure build demo test test-release test-sanitize test-fuzz clean

deps:
	./scripts/install-deps

configure: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release

build: configure
	cmake --build $(BUILD) -j$(JOBS)

# The main job on the bundled examples: inspect a damaged download, repair it, inspect the
# result, plan its mold (cut layout, printable parts, pour plan); slice a metamold-like part into G-code; then print
# our example G-code on a simulated two-printer workcell (a fresh journal).
demo: build
	mkdir -p $(DEMO_OUT)
	$(MOLDCELL) inspect examples/models/trefoil_damaged.stl
	$(MOLDCELL) repair examples/models/trefoil_damaged.stl $(DEMO_OUT)/trefoil_repaired.stl
	$(MOLDCELL) inspect $(DEMO_OUT)/trefoil_repaired.stl
	$(MOLDCELL) plan $(DEMO_OUT)/trefoil_repaired.stl -o $(DEMO_OUT)/plan
	$(MOLDCELL) slice examples/models/metamold_fins.stl --printer configs/printers/prusa_mk3s.json \
	  --material configs/materials/pla.json -o $(DEMO_OUT)/metamold_fins.gcode
	rm -rf out/workcell
	$(MOLDCELL) workcell run configs/workcell/two_sims.json
	$(MOLDCELL) workcell status configs/workcell/two_sims.json
	@echo "demo outputs: $(DEMO_OUT)/trefoil_repaired.stl, the mold in $(DEMO_OUT)/plan/ (plan.json, cut_layout.ply, volume.vtu, shell_1/2.stl, metamold_1/2.stl, silicone_1/2.stl, assembly.ply), $(DEMO_OUT)/metamold_fins.gcode, workcell journal in out/workcell/"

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
