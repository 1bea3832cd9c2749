# The project's commands name their interpreter: Debian's FEniCSx lives in /usr/bin/python3's
# dist-packages, and a python3 found first on PATH (pyenv, conda) does not see it.
PYTHON ?= /usr/bin/python3
MPIRUN ?= mpirun
OUT ?= results/discharge
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
DEBIAN_PACKAGES := python3-dolfinx python3-gmsh python3-h5py python3-mpi4py python3-petsc4py \
	python3-pytest python3-hypothesis python3-matplotlib openmpi-bin libopenblas0-pthread gcc
# OpenMPI refuses root without these; oversubscribe lets -n exceed the cores.
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
export MPLBACKEND := Agg
DEBIAN13_ENV := ../shared/tools/debian13-env
# The chroot installs its own FEniCSx list; the suite's extra (the scene fuzzer) is named here.
export DEBIAN13_EXTRA_PACKAGES := python3-hypothesis

.PHONY: deps demo test test-serial test-parallel test-debian13 meshes benchmark

deps:  ## install the Debian packages that are missing (nothing else is downloaded)
	@missing=$$(for p in $(DEBIAN_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null \
		| grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then echo "installing: $$missing"; \
		$(SUDO) apt-get update -qq && \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi

demo: deps  ## the main job: the paper's discharge on 2 cores, write results/discharge
	$(PYTHON) run.py -n 2 discharge -o $(OUT)

test: deps test-serial test-parallel  ## the whole suite, serial then under mpirun -n 2

test-serial:
	$(PYTHON) -m pytest -q tests

test-parallel:
	$(MPIRUN) -n 2 $(PYTHON) -m pytest -q -m parallel -p no:cacheprovider tests

test-debian13:  ## the suite against Debian 13's dolfinx 0.9 (chroot, built once)
	$(DEBIAN13_ENV) . -- python3 -m pytest -q -p no:cacheprovider tests
	$(DEBIAN13_ENV) . -- mpirun -n 2 python3 -m pytest -q -m parallel -p no:cacheprovider tests

meshes:  ## regenerate the stored default meshes
	$(PYTHON) -m hopper_fenicsx.mesh.geometry --out meshes

benchmark:
	$(PYTHON) benchmarks/return_map_throughput.py
