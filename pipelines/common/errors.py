"""Errors that name the problem, and the warn-by-default / raise-in-strict-mode policy.

A pipeline error during replay becomes a notification and a log line; in strict mode (tests set
``HANDOVER_STUDIO_STRICT=1``) it raises instead.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger("handover_studio")


class HandoverStudioError(Exception):
    """Base class of every error the project raises on purpose."""


class MissingDependencyError(HandoverStudioError):
    """An optional backend's package or weights are not installed; the message says how to supply them."""


class UnknownBackendError(HandoverStudioError, KeyError):
    """A backend name that is not in its registry; the message lists the valid names."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


def strict_mode() -> bool:
    return os.environ.get("HANDOVER_STUDIO_STRICT", "") not in ("", "0", "false")


def warn_or_raise(error: Exception) -> None:
    """Log ``error`` as a warning, or raise it in strict mode."""
    if strict_mode():
        raise error
    log.warning("%s", error)
