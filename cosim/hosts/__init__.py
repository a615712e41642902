"""Other hosts of an experiment's FMUs: libcosim, a container FMU, a C program, SSP export.

:mod:`~cosim.hosts.system` resolves an experiment into the system such a host is given;
:mod:`~cosim.hosts.libcosim` runs it in libcosim, :mod:`~cosim.hosts.container` packs it into one
container FMU, :mod:`~cosim.hosts.c_host` gives what a C host needs to load the FMUs,
:mod:`~cosim.hosts.ssp` writes it as an SSP 1.0 archive any SSP tool imports, and
:mod:`~cosim.hosts.compare` compares the results signal by signal.
"""
