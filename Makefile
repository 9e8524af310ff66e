# Thin wrappers: every target bootstraps what it needs, then defers to CMake presets.
# make run    build and start the station with the simulated arm (real firmware in simavr); prints the link
# make demo   the CLI tour (kinematics, firmware in simavr, one move)
# make test   build (Release and ASan+UBSan) and run every suite
# make bench  build and run the benchmarks (JSON to build/bench.json)
.PHONY: run demo test test-release test-asan bench build bootstrap clean

bootstrap:
	@scripts/bootstrap

build: bootstrap
	cmake --preset release
	cmake --build --preset release

run: build
	build/release/apps/telearm/telearm run --robot avrsim

demo: build
	scripts/demo

test: bootstrap test-release test-asan

test-release: build
	ctest --preset release

test-asan: bootstrap
	cmake --preset asan
	cmake --build --preset asan
	ctest --preset asan

bench: build
	build/release/bench/telearm_bench --benchmark_format=console --benchmark_out=build/bench.json --benchmark_out_format=json

clean:
	rm -rf build
