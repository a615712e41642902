"""Studies made of many runs: controller swaps and robustness (:mod:`~cosim.studies.swaps`), a pareto
comparison of controllers (:mod:`~cosim.studies.pareto`) and a seeded gain search
(:mod:`~cosim.studies.gain_search`, ``cosim tune``)."""
