# The two commands a new user needs:  `make demo` (main job)  and  `make test` (test suite).
# Both create or reuse .venv with pinned dependencies first.
VENV ?= .venv
PY := $(VENV)/bin/python
# DDS never leaves this machine; pick a per-run domain unless the caller chose one.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv test test-fast demo bench colcon-check clean

venv:
	@bash scripts/setup_venv.sh

test: venv
	$(PY) -m pytest test -q -ra --timeout=900 --durations=30

test-fast: venv
	$(PY) -m pytest test -q -ra -m "not slow" --timeout=600

demo: venv
	$(PY) -m detctl_ros.demo $(DEMO_ARGS)

bench: venv
	$(PY) -m pip install -q --no-deps -r requirements-bench.txt
	$(PY) benchmarks/run_all.py $(BENCH_ARGS)

colcon-check: venv  # colcon build of this package in a scratch workspace, executables where ros2 run looks
	$(PY) -m pytest -q test/test_package.py -k colcon

clean:
	rm -rf build install log runs .pytest_cache
