"""Parameter sweeps on Dask: the grid and its runs (:mod:`~cosim.sweeps.sweep`), what the workers get
(:mod:`~cosim.sweeps.worker`)."""
