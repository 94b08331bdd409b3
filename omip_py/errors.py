"""Errors of omip-py: each carries a message a user can act on and the exit code of the CLI."""

from __future__ import annotations

__all__ = ["OmipError", "InputError", "ConfigError", "UsageError"]


class OmipError(Exception):
    """Base of every error omip-py raises on purpose; the CLI prints the message, no traceback."""

    exit_code = 2


class InputError(OmipError):
    """The recording or track is missing, unreadable or unsuitable (names the path or topic)."""


class ConfigError(OmipError):
    """A configuration file or setting is invalid (names the setting)."""


class UsageError(OmipError):
    """The command line asks for something inconsistent."""
