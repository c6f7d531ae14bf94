"""The ``musclemotion`` command line (top layer: it may import everything below)."""
