"""The package's own exception: an invalid setting, said in one line before any work."""

from __future__ import annotations


class ConfigError(ValueError):
    """An invalid setting, raised before any work with one line saying what and why."""
