"""What every FMU of the project carries besides its model: the FMU shell (``fmu_base``), the entry
module through which pythonfmu's export library finds the FMU class (``pythonfmu_entry``), and the
C status shim in front of that library (``status_shim.c``, compiled into ``binaries/linux64``).

Nothing here imports the host side (``cosim``); ``cosim build`` copies these modules into each FMU
under a package name of that FMU build's own.

An FMU class of one's own (docs/tutorials/your-own-plant.md) derives from :class:`FmuShell` and lists its
variables with :func:`parameter` (``tunable=True``: settable between steps), :func:`input_`,
:func:`output` and :func:`local` (units, descriptions, ranges); its ``step`` raises
:class:`StepRefused` to refuse a step (fmi2Discard), and any other exception there is fmi2Error.
``cosim build-fmu PATH.py:CLASS`` builds it::

    from fmu_runtime import FmuShell, input_, output, parameter
"""

from .fmu_base import FmuShell, StepRefused, input_, local, output, parameter  # noqa: F401  (the public names)

__all__ = ["FmuShell", "StepRefused", "parameter", "input_", "output", "local"]
