"""Typed errors at the project's public boundaries.

Every error a user can cause derives from ``ColorgloveError``; the CLI turns
exactly these into a one-line message and a non-zero exit code, and lets any
other exception (a bug) show its traceback.
"""

from __future__ import annotations


class ColorgloveError(Exception):
    """Base of every error caused by input, configuration or artifacts."""


class ConfigError(ColorgloveError, ValueError):
    """An unknown key, a value of the wrong type or out of range, a bad preset."""


class InputError(ColorgloveError, ValueError):
    """Bad input data: wrong shape or dtype, unreadable file, missing camera."""
