"""Errors of the store. Every one carries a message fit to show a user."""

from __future__ import annotations

from fesapp.store.db import StoreError

__all__ = ["AlreadyExists", "InvalidData", "NotFound", "PermissionDenied", "StoreError"]


class NotFound(StoreError, LookupError):
    """No record with that id, code or name."""


class AlreadyExists(StoreError):
    """A unique name or code is taken, or a one-time record (the bank, a trial index) exists."""


class PermissionDenied(StoreError):
    """The acting user's role does not allow this change."""


class InvalidData(StoreError, ValueError):
    """Input that cannot be stored as given (the message says which field and why)."""
