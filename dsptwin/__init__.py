"""The thin command-line layer over firmware, plant, hil and tuning (console script ``dsptwin``)."""

__version__ = "0.1.0"
