# `make sim` sets up everything on a fresh Debian machine; `make test` tests it.
PYTHON ?= python3
SITE := $(shell $(PYTHON) -c "import sysconfig; print(sysconfig.get_path('platlib'))" 2>/dev/null)
LCM_GEN = $(SITE)/bin/lcm-gen
LCM_JAR = $(SITE)/share/java/lcm.jar
BUILD := cpp/build
STAMPS := build/stamps
LCM_TYPES := $(wildcard lcmtypes/*.lcm)
PY_TYPES := py/fgrl_msgs/__init__.py
JAVA_JAR := build/java/fgrl-lcmtypes.jar
# The generated message package, py/fgrl_msgs, must exist when pip installs the project
# editable, or the install does not map it; lcm-gen fills it in afterwards.
MSGS_PLACEHOLDER = mkdir -p py/fgrl_msgs && touch py/fgrl_msgs/__init__.py

.PHONY: sim robot system-deps python msgs cpp test test-cpp test-py lint format bench clean help

help:
	@echo "make sim    install what is missing, generate the messages, build cpp/build/fgrl-sim"
	@echo "make test   C++ tests (ctest) and Python tests (pytest on TEST_JOBS=2 workers)"
	@echo "make robot  a robot's computer: fgrl-bridge and fgrl-drive with ONNX (no simulator, no Java, no torch)"
	@echo "make lint   ruff and clang-format checks"
	@echo "make bench  fgrl-bench sim"

sim: system-deps python msgs cpp
	@echo "ready: $(BUILD)/fgrl-sim"

# A robot's computer (Raspberry Pi OS or Ubuntu on a Pi): the project's base dependencies alone,
# what fgrl-bridge and fgrl-drive with an ONNX policy need (no simulator, no Java, no torch).
# ROS2=1 adds the bridge's ROS 2 transport (cyclonedds: deploy/README.md says what its build
# needs where no wheel exists). lcm-gen comes with the lcm wheel; only the Python message types
# are generated.
robot:
	$(MSGS_PLACEHOLDER)
	$(PYTHON) -m pip install --quiet -e ".$(if $(ROS2),[ros2])"
	rm -rf py/fgrl_msgs
	$$($(PYTHON) -c "import sysconfig; print(sysconfig.get_path('platlib'))")/bin/lcm-gen --python --ppath py $(LCM_TYPES)
	$(PYTHON) -m pip check
	$(PYTHON) -m fgrl_deploy.bridge --help > /dev/null
	$(PYTHON) -m fgrl_deploy.drive --help > /dev/null
	@echo "ready: fgrl-bridge, fgrl-drive (models/*.onnx)"

system-deps:
	@scripts/install-system-deps.sh

# The Python package, editable, into the active environment (torch pinned to
# the CPU build in pyproject.toml). Re-run only when pyproject.toml changes.
# Also re-run when the environment's fgrl is another checkout's.
python: $(STAMPS)/python
	@$(PYTHON) -c "import fgrl, fgrl_msgs, pathlib, sys; sys.exit(any(pathlib.Path(m.__file__).resolve().parent != pathlib.Path(p).resolve() for m, p in ((fgrl, 'py/fgrl'), (fgrl_msgs, 'py/fgrl_msgs'))))" 2>/dev/null \
	  || { $(MSGS_PLACEHOLDER); $(PYTHON) -m pip install --quiet -e ".[train,ros2,dev,peer]"; }
$(STAMPS)/python: pyproject.toml
	$(MSGS_PLACEHOLDER)
	$(PYTHON) -m pip install --quiet -e ".[train,ros2,dev,peer]"
	@mkdir -p $(STAMPS) && touch $@

msgs: $(PY_TYPES) $(JAVA_JAR)

$(PY_TYPES): $(LCM_TYPES) $(STAMPS)/python
	rm -rf py/fgrl_msgs
	$(LCM_GEN) --python --ppath py $(LCM_TYPES)

$(JAVA_JAR): $(LCM_TYPES) $(STAMPS)/python
	rm -rf build/java && mkdir -p build/java/src build/java/classes
	$(LCM_GEN) --java --jpath build/java/src $(LCM_TYPES)
	javac -nowarn -cp $(LCM_JAR) -d build/java/classes $$(find build/java/src -name '*.java')
	jar cf $@ -C build/java/classes .

cpp: $(STAMPS)/python
	@mkdir -p build
	cmake -S cpp -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -Dlcm_DIR=$(SITE)/lib/lcm/cmake -DLCM_GEN=$(LCM_GEN) > build/cmake-configure.log 2>&1 || (cat build/cmake-configure.log; exit 1)
	cmake --build $(BUILD) -j2

test: test-cpp test-py

test-cpp:
	ctest --test-dir $(BUILD) --output-on-failure -j2

# Two workers on CI's two cores save a third (pytest 37 -> 25 minutes here, docs/benchmarks.md):
# the process tests seem to leave a core idle much of the time. Each test has its own bus and
# directories, so workers cannot hear each other. TEST_JOBS=0 runs them in one process.
TEST_JOBS ?= 2
test-py:
	$(PYTHON) -m pytest -q -n $(TEST_JOBS) --dist worksteal

lint:
	$(PYTHON) -m ruff check py deploy tests examples scripts
	$(PYTHON) -m ruff format --check py deploy tests examples scripts
	@command -v clang-format >/dev/null || { echo "make lint needs clang-format: apt-get install clang-format"; exit 1; }
	clang-format --dry-run --Werror cpp/sim/*.cpp cpp/sim/*.hpp cpp/tests/*.cpp cpp/clients/*.c

format:
	$(PYTHON) -m ruff format py deploy tests examples scripts
	$(PYTHON) -m ruff check --fix py deploy tests examples scripts
	clang-format -i cpp/sim/*.cpp cpp/sim/*.hpp cpp/tests/*.cpp cpp/clients/*.c

bench:
	fgrl-bench sim

clean:
	rm -rf $(BUILD) build py/fgrl_msgs
