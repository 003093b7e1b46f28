"""Device drivers and mock devices. They never import fesapp (tests/test_layers.py)."""

import logging

# A library's loggers get a NullHandler only (logging HOWTO, "Configuring Logging for a
# Library"): without it Python's last-resort handler prints every driver warning to stderr in
# any process that configured no logging (the real-time process), beside the one-line error.
logging.getLogger("drivers").addHandler(logging.NullHandler())
