"""Exports of a design: the C99 controller and the python-control adapters."""
