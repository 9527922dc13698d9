"""Small shared package: the DBC codec, E2E protection, errors, bus opening, clocks.

Imports python-can and cantools only — never numpy/scipy, never :mod:`ecu` or :mod:`plant`.
"""
