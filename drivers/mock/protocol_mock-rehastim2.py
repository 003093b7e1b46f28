"""pyserial URL handler for mock-rehastim2:// (module name = "protocol_" + scheme, see
drivers.mock.rehastim2_serial for why the file name carries a hyphen)."""

from drivers.mock.rehastim2_serial import Serial

__all__ = ["Serial"]
