"""Typed errors: each says what went wrong and what to do."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fuzzyctl.sim.trajectory import Trajectory


class FuzzyctlError(Exception):
    """Base class of fuzzyctl's errors."""


class ConfigError(FuzzyctlError, ValueError):
    """A parameter or configuration value is invalid; the message names it."""


class ModelError(FuzzyctlError, ValueError):
    """An MJCF model, joint or actuator cannot be used; the message lists what exists."""


class ResultsError(FuzzyctlError, ValueError):
    """A results folder or file cannot be used (missing, incomplete, unreadable, or not
    writable); the message names it and says what to do."""


class DivergenceError(FuzzyctlError, RuntimeError):
    """A rollout left its bounds or produced non-finite values.

    Attributes:
        trajectory: everything simulated up to (and including) the last finite sample.
    """

    def __init__(self, message: str, trajectory: Trajectory):
        super().__init__(message)
        self.trajectory = trajectory
