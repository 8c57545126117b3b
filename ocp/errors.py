"""The errors ocp raises about its own inputs.

ocp names what it was given by its own parameter names (``GuidanceProblem.target``,
``DirectCollocation.intervals``); the file format and the command line map them onto their own
keys and flags (:mod:`problems.spec`), so ocp never speaks of files or flags.
"""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """A parameter of an ocp object that cannot be used: ``owner`` (the class), ``parameter`` (its field) and why.

    The message starts with the parameter's name (``target must be ...``), so that it reads whole on its own.
    """

    def __init__(self, owner: str, parameter: str, message: str):
        super().__init__(message)
        self.owner, self.parameter = owner, parameter
