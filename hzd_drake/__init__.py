"""hzd-drake: human-like prosthesis walking on Drake (Gehlhar & Ames), from a subject to a controller."""

__version__ = "0.1.0"
