"""Parameter sweeps on Dask: a sweep of one experiment (:mod:`~cosim.sweeps.sweep`), its points
(:mod:`~cosim.sweeps.points`), one run (:mod:`~cosim.sweeps.tasks`), the FMUs shipped to the workers
(:mod:`~cosim.sweeps.shipping`), running the runs on a Dask cluster (:mod:`~cosim.sweeps.cluster`),
what the workers get (:mod:`~cosim.sweeps.worker`), the table and folder a sweep writes
(:mod:`~cosim.sweeps.outputs`)."""
