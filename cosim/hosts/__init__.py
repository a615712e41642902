"""Other hosts of an experiment's FMUs: libcosim, a container FMU, a C program, SSP export.

:mod:`~cosim.hosts.libcosim` loads a system for them and runs it there; :mod:`~cosim.hosts.ssp`
writes an experiment as an SSP 1.0 archive any SSP tool imports.
"""
