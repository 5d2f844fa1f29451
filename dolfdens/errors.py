"""Exceptions that carry a message for the user rather than a traceback."""
from __future__ import annotations


class InputError(ValueError):
    """Bad user input (a value, a file, a configuration key): the message names it and what is allowed.

    The command line prints the message and exits with status 2, without a traceback.
    """


class SimulationAborted(RuntimeError):
    """A run stopped on a failed health check (inverted element, NaN, energy balance, Newton).

    ``reason`` is a one-line explanation naming the step, time and location; the last good state
    has been saved when this is raised by a solver.
    """

    def __init__(self, reason: str, step: int | None = None, time: float | None = None,
                 location: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.step = step
        self.time = time
        self.location = location


class RunawayMotion(ArithmeticError):
    """A force hook met node positions that are not finite or have run far off the section.

    Raised between health checks by code that cannot work on such positions (the contact search);
    the explicit stepper turns it into the same abort as a NaN found by its health check.
    """
