"""Screens of the therapist UI, one module per screen."""
