"""One run of an experiment: the run itself (:mod:`~cosim.runs.runner`), its result (:mod:`~cosim.runs.run`),
its files (:mod:`~cosim.runs.outputs`) in a folder locked and replaced whole (:mod:`~cosim.runs.folders`),
stopping it by a signal (:mod:`~cosim.runs.signals`), its console lines (:mod:`~cosim.runs.progress`), what
produced it (:mod:`~cosim.runs.provenance`) and what an FMU or experiment lets a user set (:mod:`~cosim.runs.info`).
"""
