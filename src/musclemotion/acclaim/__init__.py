"""Acclaim ASF/AMC: read (exact, vectorised), write (repr-exact), check against limits."""

from .amc import format_amc, motion_layout, parse_amc, read_amc, write_amc
from .asf import format_asf, parse_asf, read_asf, write_asf
from .limits import check_limits, limit_bounds

__all__ = ["check_limits", "format_amc", "format_asf", "limit_bounds", "motion_layout",
           "parse_amc", "parse_asf", "read_amc", "read_asf", "write_amc", "write_asf"]
