# gomp_ros: set-up, tests and tools. `make demo` and `make test` are all a fresh machine needs.
#
#   make venv   .venv with ROS 2 Jazzy (ros-jazzy-* wheels), gomp_interfaces built, gomp_ros editable
#   make test   ruff + the whole pytest suite (what .ci/run runs)
#   make test-generic  the planner's tests with numba's portable kernels (.ci/run runs it too)
#   make lint   ruff only
#   make demo   the planner on the bundled sample scene
#   make bench  the benchmark table
#   make soak   the node on its defaults under a 30 Hz camera and back-to-back picks for SOAK_S s (default 600),
#               once with a reliable and once with a best-effort camera, a table each (SOAK_ARGS: more options,
#               e.g. --camera reliable, --size 1280x720; python -m gomp_ros.tools.soak --help)
#   make constraints  re-pin requirements/constraints.txt from the current .venv
#   make clean  colcon/pip build outputs and caches; make distclean also removes .venv

PYTHON ?= python3.11
VENV := .venv
VPY := $(VENV)/bin/python
PIP := $(VPY) -m pip --disable-pip-version-check
CONSTRAINTS := requirements/constraints.txt
STAMP := $(VENV)/.gomp_ros-installed
KERNELS_STAMP := $(VENV)/.gomp_ros-kernels

# Anything that changes what make venv installs re-runs it.
VENV_INPUTS := $(wildcard requirements/*.txt) \
	gomp_interfaces/pyproject.toml gomp_interfaces/CMakeLists.txt gomp_interfaces/package.xml \
	$(wildcard gomp_interfaces/cmake/*.cmake gomp_interfaces/msg/*.msg gomp_interfaces/srv/*.srv) \
	setup.py setup.cfg package.xml

# Tests and tools talk DDS on this machine only, on a domain of their own per run.
ROS_ENV = ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$$(( $$$$ % 100 + 1 ))

PYTEST_ARGS ?=
# JUNIT=path writes a JUnit XML report there (.ci/run uses it to check that tests ran).
JUNIT ?=

.PHONY: venv test test-generic lint demo bench soak constraints clean distclean

venv: $(STAMP) $(KERNELS_STAMP)

$(STAMP): $(VENV_INPUTS)
	@test -x $(VPY) || { echo "creating $(VENV) with $(PYTHON)"; $(PYTHON) -m venv $(VENV); }
	@touch $(VENV)/COLCON_IGNORE
	$(PIP) install -q -c $(CONSTRAINTS) -r requirements/base.txt -r requirements/build.txt -r requirements/dev.txt
	@# The build tools are in the venv now: build against them instead of a second isolated copy.
	$(PIP) install -q -c $(CONSTRAINTS) --no-build-isolation ./gomp_interfaces
	$(PIP) install -q -c $(CONSTRAINTS) --no-build-isolation --no-deps -e .
	$(VPY) -c "from gomp_interfaces.srv import PlanPick; from gomp_interfaces.msg import PlanResult, CandidateResult"
	@touch $@

# numba's cache of the planner's kernels, compiled again whenever they change (else the first planning
# process after a change compiles them inside its first request's time budget)
# (numba keys a cached kernel on its own file only: one that inlines another module's loops would keep a stale
# copy, so the cache is dropped first)
$(KERNELS_STAMP): $(STAMP) $(wildcard gomp_ros/core/*_kernels.py) gomp_ros/core/pathtime.py gomp_ros/core/precompile.py
	rm -f gomp_ros/core/__pycache__/*.nbi gomp_ros/core/__pycache__/*.nbc
	$(VPY) -m gomp_ros.core.precompile
	@touch $@

test: venv
	$(VENV)/bin/ruff check gomp_ros test
	$(ROS_ENV) $(VPY) -m pytest test $(if $(JUNIT),--junitxml=$(JUNIT)) $(PYTEST_ARGS)

# The planner's tests again with numba's portable kernels (NUMBA_CPU_NAME=generic: other round-off than the
# host's build, as another CPU has): a test that holds only on one CPU's numerical path fails here first.
PLANNER_TESTS := $(addprefix test/core/test_,planner.py timeopt.py obstacles.py obstacles_robot.py arm.py robotcheck.py \
	robot.py ik.py check.py heightmap.py setbound.py pathtime.py cells.py approach.py arms.py)
test-generic: venv
	NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=$(CURDIR)/out/numba-generic $(VPY) -m gomp_ros.core.precompile
	$(ROS_ENV) NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=$(CURDIR)/out/numba-generic \
		$(VPY) -m pytest $(PLANNER_TESTS) $(if $(JUNIT),--junitxml=$(JUNIT:.xml=-generic.xml)) $(PYTEST_ARGS)

lint: venv
	$(VENV)/bin/ruff check gomp_ros test

demo: venv
	$(ROS_ENV) $(VPY) -m gomp_ros.tools.demo

bench: venv
	$(ROS_ENV) $(VPY) -m gomp_ros.tools.bench

SOAK_S ?= 600
SOAK_ARGS ?=
soak: venv
	$(ROS_ENV) $(VPY) -m gomp_ros.tools.soak --seconds $(SOAK_S) $(SOAK_ARGS)

constraints:
	@test -x $(VPY) || { echo "no $(VENV): run make venv first"; exit 1; }
	{ echo "# Exact versions make venv installs, from a tested .venv (regenerate: make constraints)."; \
	  $(VPY) requirements/freeze.py; } > $(CONSTRAINTS).new && mv $(CONSTRAINTS).new $(CONSTRAINTS)

clean:
	rm -rf build install log out .ruff_cache .pytest_cache *.egg-info gomp_interfaces/build
	find gomp_ros test -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
