"""pyserial URL handler for mock-p24:// (module name = "protocol_" + scheme)."""

from drivers.mock.p24_serial import Serial

__all__ = ["Serial"]
