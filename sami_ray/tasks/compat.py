"""Adapters to the pinned third-party versions, in one place."""

from __future__ import annotations


def quiet_robotics_import() -> None:
    """gymnasium-robotics 1.4.2 prints a notice about its Adroit environments (which we do not use) to
    stderr on import, i.e. in every Ray worker; drop that one notice before the import."""
    try:
        import farama_notifications
    except ImportError:
        return
    farama_notifications.notifications.pop("gymnasium_robotics", None)
