"""The exceptions of bad input: each is one message naming what was wrong and what is allowed,
and exit status 2 on the command line."""

from __future__ import annotations


class ConfigError(ValueError):
    """A config that cannot be used; the message names file, key, value and what is allowed."""


class SetupError(ConfigError):
    """JAX runs (or would run) with other settings than ``setup()`` makes: exit status 2."""


class OutputError(ConfigError):
    """A results directory that cannot be used or written (exists, not writable, disk full,
    a resume against another config): exit status 2."""
