"""Benchmarks of the explicit step and of contact: they time, they do not check (``dolfdens bench``).

* :mod:`.step` — element-steps per second per core of the explicit step with the linear, the
  SVK and the Hencky law, and of Akantu's explicit solver on the same mesh when it is installed;
* :mod:`.contact` — time per step with and without the contact hooks on a densified section;
* :mod:`.timing` — the timed loops both use (median of repeats, the slowest rank's wall time).

Each benchmark returns its figures as one dict, in the order ``dolfdens bench`` prints them.
"""
from dolfdens.benchmarks.contact import SEARCH_EVERY, contact_benchmark
from dolfdens.benchmarks.step import (E_MPA, MASS_SCALING, NU, RHO_KG_M3, akantu_rate, default_mesh, explicit_solver,
                                      step_benchmark)
from dolfdens.benchmarks.timing import timed_frozen_steps, timed_steps

__all__ = ["E_MPA", "MASS_SCALING", "NU", "RHO_KG_M3", "SEARCH_EVERY", "akantu_rate", "contact_benchmark",
           "default_mesh", "explicit_solver", "step_benchmark", "timed_frozen_steps",
           "timed_steps"]
