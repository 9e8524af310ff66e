# Thin wrappers: every target bootstraps what it needs, then defers to CMake presets.
# make run    build and start the station with the simulated arm (real firmware in simavr); prints the link.
#             Installs only deps/debian.txt and builds only what it runs (RUN_TARGETS below);
#             RUN_ARGS adds options to telearm run, e.g. make run RUN_ARGS="--port 0"
# make demo   the CLI tour (kinematics, firmware in simavr, one move)
# make test   build (Release and ASan+UBSan) and run every suite (scripts/test; one after the
#             other: make test-release test-asan)
# make bench  build and run the benchmarks (JSON to build/bench.json)
# make install  build what runs and install it: cmake --install under PREFIX (default /usr/local;
#               DESTDIR stages it elsewhere), GNU layout (cmake/TelearmInstall.cmake)
# make package  the .deb (CPack) in build/: sudo apt install ./build/telearm_*.deb
# make fuzz-long  (not CI, not part of test) every libFuzzer target to FUZZ_RUNS executions
#                 each (default 10^7; asan preset), printing each one's count and rate
.PHONY: install package run demo test test-release test-asan bench fuzz-long build build-run bootstrap bootstrap-test clean

# What the station needs at run time: itself, the simulator, the firmware that runs in it and the UI
# it serves (apps/, firmware/CMakeLists.txt, web/CMakeLists.txt).
RUN_TARGETS = telearm telearm-avrsim telearm_firmware telearm_web
RUN_ARGS ?=
# What the install and the .deb carry: those and the bus-servo emulator.
INSTALL_TARGETS = $(RUN_TARGETS) telearm-bussim
PREFIX ?= /usr/local
DESTDIR ?=

# bootstrap: deps/debian.txt and the UI's npm packages; bootstrap-test adds deps/debian-test.txt.
bootstrap:
	@scripts/bootstrap run

bootstrap-test:
	@scripts/bootstrap test

# The release tree without forcing the suites on: they are built when their packages are there
# (CMakeLists.txt), and only RUN_TARGETS are built here either way.
build-run: bootstrap
	cmake --preset release
	cmake --build --preset release --target $(RUN_TARGETS)

build: bootstrap-test
	cmake --preset release -DTELEARM_BUILD_TESTS=ON -DTELEARM_BUILD_BENCH=ON
	cmake --build --preset release

install: build-run
	cmake --build --preset release --target $(INSTALL_TARGETS)
	DESTDIR="$(DESTDIR)" cmake --install build/release --prefix "$(PREFIX)"

package: build-run
	cmake --build --preset release --target $(INSTALL_TARGETS)
	cpack --config build/release/CPackConfig.cmake -B build
	@ls build/telearm_*.deb

run: build-run
	build/release/apps/telearm/telearm run --robot avrsim $(RUN_ARGS)

demo: build-run
	scripts/demo

# scripts/test: the Release suites run while the ASan tree builds at idle priority.
test: bootstrap-test
	scripts/test

test-release: build
	ctest --preset release

test-asan: bootstrap-test
	cmake --preset asan -DTELEARM_BUILD_TESTS=ON
	cmake --build --preset asan
	ctest --preset asan

bench: build
	build/release/bench/telearm_bench --benchmark_format=console --benchmark_out=build/bench.json --benchmark_out_format=json

FUZZ_RUNS ?= 10000000
FUZZ_TARGETS = protocol firmware script bus imu
FUZZ_DIR = build/asan/fuzz-long

# The grown corpora stay in $(FUZZ_DIR)/work between runs; crashes land there as TARGET-crash-*.
fuzz-long: bootstrap-test
	cmake --preset asan -DTELEARM_BUILD_TESTS=ON
	cmake --build --preset asan --target telearm_fuzz_seeds $(addprefix telearm_fuzz_,$(FUZZ_TARGETS))
	build/asan/tests/fuzz/telearm_fuzz_seeds $(FUZZ_DIR)
	@for t in $(FUZZ_TARGETS); do \
	  echo "fuzz-long: $$t: $(FUZZ_RUNS) runs (log $(FUZZ_DIR)/$$t.log)"; \
	  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	    build/asan/tests/fuzz/telearm_fuzz_$$t -runs=$(FUZZ_RUNS) -timeout=10 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/$$t- $(FUZZ_DIR)/work/$$t $(FUZZ_DIR)/seeds/$$t >$(FUZZ_DIR)/$$t.log 2>&1 \
	    || { tail -40 $(FUZZ_DIR)/$$t.log; echo "fuzz-long: $$t FAILED"; exit 1; }; \
	  grep -E '^Done [0-9]+ runs|stat::number_of_executed_units|stat::average_exec_per_sec' $(FUZZ_DIR)/$$t.log | sed "s/^/fuzz-long: $$t: /"; \
	done

clean:
	rm -rf build
