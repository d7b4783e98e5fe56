"""Bench data: import a DAQ recording (MDF4, TDMS, CSV) into a bag, compare it with the twin, calibrate.

A regular package (it was a namespace package without this file, which ``find_packages`` in setup.py
skips: a non-editable install had no ``valvetrain_twin.bench``).
"""
