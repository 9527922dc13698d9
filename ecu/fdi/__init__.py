"""Pure numerical core of the ECU (numpy/scipy only): model, observer, bank, decision, monitor, core.

No CAN, no clock, no file I/O: the shell (:mod:`ecu.app`, :mod:`ecu.cli`, ...) feeds it decoded inputs.
"""
