"""The exceptions of platoon-smo, one small module for every layer.

Each subclasses the built-in that a caller would expect (python-control's
``ControlDimension(ValueError)`` pattern), so ``except ValueError`` still works.
"""

__all__ = ["ParameterError", "ModelError", "AssumptionViolated", "SolverFailed", "SignalError"]


class ParameterError(ValueError):
    """A parameter file or CLI argument is malformed: names the key, the value and what was expected."""


class ModelError(ValueError):
    """A linear model (A, B, E, F, C, c~) has inconsistent shapes or is not over positive symbols."""


class AssumptionViolated(ValueError):
    """A design is asked for that violates an assumption the requested object needs (e.g. `ass:polesE`)."""


class SolverFailed(RuntimeError):
    """A convex solver returned a status outside the accepted set, or its result failed re-verification."""


class SignalError(ValueError):
    """A signal handed to the observer or simulator is non-finite or has the wrong shape."""
