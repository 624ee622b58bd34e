"""scan2sim: from a microCT scan of an animal to a rigged, simulated, rendered body."""

__version__ = "0.1.0"
