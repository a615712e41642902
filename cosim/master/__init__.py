"""The master: FMUs, connections and time, no physics.

- :mod:`~cosim.master.loop`: :class:`~cosim.master.loop.Master`, the stepping loop (Python, or the
  native one) and its errors;
- :mod:`~cosim.master.stepper`: the native loop (``stepper.c``), compiled once and loaded;
- :mod:`~cosim.master.fmi3`: FMI 3.0 FMUs, each instance behind the loops' FMI 2.0 calls
  (``fmi3_adapter.c``);
- :mod:`~cosim.master.opening`: an FMU file checked, extracted into the FMU cache and reused;
- :mod:`~cosim.master.variables`: variables by name, value conversion, ranges, typed get and set;
- :mod:`~cosim.master.initialisation`: the initialisation exchange's order and algebraic loops;
- :mod:`~cosim.master.messages`: the FMUs' log messages, routed to their master;
- :mod:`~cosim.master.budget`: how much a run may record;
- :mod:`~cosim.master.coupling`: what a connection does to a value on its way;
- :mod:`~cosim.master.result`: the one result type of a run.

It stands on the FMUs' builder (:mod:`cosim.fmus`) and the shared small modules of :mod:`cosim`
only; nothing here knows experiments, figures or the CLI.
"""
