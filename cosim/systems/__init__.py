"""Systems as data: experiment files, SSP archives read in, input files, the controller slot.

:mod:`~cosim.systems.experiments` (the built-in experiments and experiment files),
:mod:`~cosim.systems.ssp_reader` (any SSP 1.0 archive as experiment data),
:mod:`~cosim.systems.ssp_cache` (the archives' FMUs, extracted once),
:mod:`~cosim.systems.inputs` (values of unconnected inputs over time),
:mod:`~cosim.systems.controllers` (controller swaps) and :mod:`~cosim.systems.tuning` (the bias
path as a PID, the input gain GB). Below the runs, above the master.
"""
