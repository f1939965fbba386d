"""Figures (matplotlib, imported by the functions that draw, not by this module)."""

__all__: list[str] = []
