"""Scan file readers."""

from oreos.io.readers import FORMATS, clean_points, guess_format, read_scan

__all__ = ["FORMATS", "clean_points", "guess_format", "read_scan"]
