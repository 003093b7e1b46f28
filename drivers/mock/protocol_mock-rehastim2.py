"""pyserial URL handler for mock-rehastim2:// (module name = "protocol_" + scheme, see
drivers.mock.serial_url for why the file name carries a hyphen)."""

from drivers.mock.rehastim2_serial import Serial

__all__ = ["Serial"]
