"""The compiled C kernels of the explicit step, in one place.

* :mod:`.loader` compiles a kernel on first use (cffi) and caches it;
* each kernel is ``NAME.c`` with its declarations in ``NAME.h`` (package data), and a Python
  wrapper that lays out its data and checks what it hands to C:
  :mod:`.forces` (``internal_force.c``: the internal force of the wall laws with the bulk
  viscosity, and the inversion barrier), :mod:`.update` (``central_difference.c``: the
  velocity and position updates) and :mod:`.contact` (``self_contact.c``: the pair search, and
  projection, gap and penalty force of self-contact);
* :func:`on_every_rank` builds a kernel once per node under MPI and takes it on all ranks or none.

The UFL forms of :mod:`dolfdens.model.materials` stay the definition of every law; the tests check
each kernel against dolfinx's assembly of them (the contact kernel against its numpy reference), and every caller falls back to dolfinx or numpy
when a kernel cannot be built (:class:`NativeKernelUnavailable`).
"""
from dolfdens.native.loader import NativeKernelUnavailable, cache_directory, double_pointers, load, on_every_rank

__all__ = ["NativeKernelUnavailable", "cache_directory", "double_pointers", "load", "on_every_rank"]
