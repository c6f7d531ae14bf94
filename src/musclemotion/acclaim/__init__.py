"""Acclaim ASF/AMC: read (exact, vectorised), write (repr-exact), check against limits."""

from .asf import format_asf, parse_asf, read_asf, write_asf

__all__ = ["format_asf", "parse_asf", "read_asf", "write_asf"]
