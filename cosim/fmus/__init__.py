"""The project's FMUs: building them from the model code.

:mod:`~cosim.fmus.build` builds an FMU and tells a stale one; :mod:`~cosim.fmus.sources` names
the FMUs and their classes; :mod:`~cosim.fmus.bundle` collects and stages the code an FMU
carries; :mod:`~cosim.fmus.stamp` is the content stamp its GUID derives from;
:mod:`~cosim.fmus.model_description` writes its model description; :mod:`~cosim.fmus.binaries`
gives its binaries (the status shim, pythonfmu's export library).
"""
