# dolfdens — the two commands a user needs:
#   make demo   set up (if needed) and run the main job
#   make test   set up (if needed) and run the whole test suite (serial, then 2 MPI ranks)
#   make test-long  the full-length verification runs the suite leaves out (a P1 run to 50 %; ~20 min)
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
# Open MPI refuses to start as root unless told; only set when we are root.
MPIRUN := $(if $(filter 0,$(shell id -u)),OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1) \
          OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_btl_tcp_if_include=lo mpirun --oversubscribe
PYTEST_ARGS ?=

.PHONY: setup setup-test test test-long test-serial test-mpi demo meshes bench clean-venv

setup:
	@tools/setup.sh

# the suite also needs Debian's ParaView (it checks that ParaView reads a run's fields.xdmf)
setup-test:
	@tools/setup.sh --test

test: setup-test
	@echo "== serial tests =="
	$(PY) -m pytest -q $(PYTEST_ARGS)
	@echo "== MPI tests (mpirun -n 2) =="
	$(MPIRUN) -n 2 $(PY) -m pytest -q -m mpi --with-mpi -p no:cacheprovider $(PYTEST_ARGS)
	@echo "== all tests passed =="

test-long: setup-test
	$(PY) -m pytest -q --long -m long $(PYTEST_ARGS)

test-serial: setup-test
	$(PY) -m pytest -q $(PYTEST_ARGS)

test-mpi: setup-test
	$(MPIRUN) -n 2 $(PY) -m pytest -q -m mpi --with-mpi -p no:cacheprovider $(PYTEST_ARGS)

DEMO_RANKS ?= 2

demo: setup
	$(MPIRUN) -n $(DEMO_RANKS) $(VENV)/bin/dolfdens demo

meshes: setup
	$(PY) meshes/regenerate.py

clean-venv:
	rm -rf $(VENV)
