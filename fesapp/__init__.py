"""fesapp: FES upper-limb rehabilitation with estimation-based multiple-model ILC (EMMILC)."""

__version__ = "0.1.0"
