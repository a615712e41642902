"""Testing co-simulation results with pytest: assertions (:mod:`~cosim.testing.assertions`, also
``cosim compare``) and the pytest plugin (:mod:`~cosim.testing.plugin`, entry point ``pytest11``)::

    from cosim.testing import assert_results_close, assert_metric, compare_results
"""

from cosim.testing.assertions import *  # noqa: F401,F403  (the public names)
from cosim.testing.assertions import __all__  # noqa: F401
