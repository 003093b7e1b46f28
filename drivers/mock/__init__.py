"""Mock devices that speak the real wire protocols (for tests, demos and training)."""

from drivers.mock.rehastim2_serial import register as register_rehastim2_url

register_rehastim2_url()  # importing drivers.mock is enough to open mock-rehastim2:// URLs


def register() -> None:
    """Register every mock URL scheme with its library (idempotent)."""
    register_rehastim2_url()
