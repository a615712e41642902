"""Co-simulation of the sliding-mode neuro-controller: build, master, experiments, CLI (the host side).

What goes into an FMU is in ``fmu_runtime`` (the shell, the entry module, the status shim),
``controller_fmu`` and ``plant_models``; ``cosim build`` bundles it per FMU.

The public Python API (docs/reference/python-api.md), importable from here::

    import cosim
    run = cosim.run_experiment("belt-sigmoid", {"BeltDrive.m_load": 4.0}, stop_time=1.0)
    run.metrics["e_rms"]                      # m; a failed run raised cosim.RunFailed instead
    cosim.assert_results_close(run, "reference.csv", rtol=1e-6)

The names are imported on first use, so ``import cosim`` stays cheap.
"""

#: the project's version (also in every FMU's modelDescription.xml, and ``cosim --version``)
__version__ = "0.2.0"
#: the project's distribution name (pip)
DISTRIBUTION = "sliding-mode-neuro-fmi"

#: public name -> module that defines it (imported on first use)
_API = {
    "run_experiment": "cosim.runs.runner", "Run": "cosim.runs.run", "RunFailed": "cosim.runs.run",
    "write_outputs": "cosim.runs.outputs",
    "Result": "cosim.master.result",
    "Experiment": "cosim.systems.experiments", "Channel": "cosim.systems.experiments", "load_experiment": "cosim.systems.experiments",
    "get_experiment": "cosim.systems.experiments", "EXPERIMENTS": "cosim.systems.experiments",
    "ExperimentFileError": "cosim.systems.experiments",
    "Master": "cosim.master.loop", "CoSimulationError": "cosim.master.loop", "ConfigurationError": "cosim.master.loop",
    "run_sweep": "cosim.sweeps.sweep:sweep",           # (cosim.sweeps.sweep is the module)
    "compare_results": "cosim.testing", "assert_results_close": "cosim.testing", "assert_metric": "cosim.testing",
    "build_all": "cosim.fmus.build",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    import importlib
    module, _, attr = module.partition(":")
    value = getattr(importlib.import_module(module), attr or name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_API))
