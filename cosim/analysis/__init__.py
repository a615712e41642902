"""What is computed from a result: metrics (:mod:`~cosim.analysis.metrics`) and figures.

The figures: of a run (:mod:`~cosim.analysis.figures`, the piezo pair's in
:mod:`~cosim.analysis.figures_piezo`), of a sweep (:mod:`~cosim.analysis.figures_sweep`) and of a
pareto study (:mod:`~cosim.analysis.figures_pareto`), drawn with :mod:`~cosim.analysis.figure_parts`.
"""
