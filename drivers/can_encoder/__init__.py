"""The elbow encoder: a CiA 406 CANopen absolute encoder through python-can and canopen.
`driver` (the `CanEncoder` sensor: bus, start, supervision, each received frame), `setup` (the
SDO start sequence and the SDO answer pump of polled mode), `reception` (frame counts, the
listener, the CiA 301 filter in front of canopen). Its faults are drivers.errors."""

from drivers.can_encoder.driver import CanEncoder

__all__ = ["CanEncoder"]
