"""The dashboard's own error: a request from a tab that cannot be served."""

from __future__ import annotations

from pipelines.common.errors import HandoverStudioError


class DashboardError(HandoverStudioError):
    """A request from the GUI that cannot be served (a path outside the folder, a recording without images)."""
