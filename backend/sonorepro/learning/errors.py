"""Typed errors of the learning library; each message says what to fix."""

from __future__ import annotations


class LearningError(ValueError):
    """Base class of every bad-input error the learning library raises."""


class DemonstrationError(LearningError):
    """A demonstration file or array cannot be used: wrong header, bad time stamps, NaNs, no tracking, no contact."""


class ModelFormatError(LearningError):
    """A saved model file is not a sonorepro force model, is of an unsupported format version, or is corrupt."""


class NotFittedError(LearningError):
    """An estimator was used before ``fit`` was called."""
