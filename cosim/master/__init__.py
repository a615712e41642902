"""The master: FMUs, connections and time, no physics.

It owns the stepping loop (:mod:`cosim.master.loop`, :class:`~cosim.master.loop.Master`), what a
connection does to a value (:mod:`cosim.master.coupling`) and the one result type of a run
(:mod:`cosim.master.result`).
It stands on the FMUs' builder (:mod:`cosim.fmus`) and the shared small modules of :mod:`cosim` only;
nothing here knows experiments, figures or the CLI.
"""
