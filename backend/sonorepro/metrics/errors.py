"""Typed errors of the metrics package: each message says what is wrong with the input and how to fix it."""

from __future__ import annotations


class MetricsError(ValueError):
    """An input cannot be scored (empty, mismatched or malformed); the message says what to fix."""


class NoContactError(MetricsError):
    """A force trace never reaches the contact threshold, so it has no contact start to align on."""


class MissingImagesError(MetricsError):
    """A recording has no ultrasound frames inside its contact span, so image metrics cannot be computed."""


class ImageMismatchError(MetricsError):
    """Two recordings' frames differ in shape or pixel spacing, so they cannot be compared pixel by pixel."""
