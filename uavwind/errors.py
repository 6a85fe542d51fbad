"""The exceptions of bad input: each is one message naming what was wrong and what is allowed,
and exit status 2 on the command line."""

from __future__ import annotations


class ConfigError(ValueError):
    """A config that cannot be used; the message names file, key, value and what is allowed."""


class OptionError(ConfigError):
    """A run option (not a config key) that cannot be used.  Its message names the option as
    a Python caller spells it (``workers=0``); ``flag_message`` as the command line does
    (``--workers 0``), so each face reports what its user typed.

    Attributes:
        option: the option's name (``workers``, ``devices``, ...).
        value: the value given.
        allowed: what the option accepts (or when it may be given).
    """

    def __init__(self, option: str, value, allowed: str):
        self.option, self.value, self.allowed = option, value, allowed
        super().__init__(f"{option}={value!r}: must be {allowed}")

    def flag_message(self) -> str:
        flag = "--" + self.option.replace("_", "-")
        given = flag if self.value is True else f"{flag} {self.value}"
        return f"{given}: must be {self.allowed}"


class SetupError(ConfigError):
    """JAX runs (or would run) with other settings than ``setup()`` makes: exit status 2."""


class OutputError(ConfigError):
    """A results directory that cannot be used or written (exists, not writable, disk full,
    a resume against another config): exit status 2."""
