"""Widgets of the therapist UI."""
