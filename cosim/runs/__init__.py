"""One run of an experiment: the runner (:mod:`~cosim.runs.runner`), what produced it
(:mod:`~cosim.runs.provenance`) and what an FMU or experiment lets a user set (:mod:`~cosim.runs.info`).
"""
