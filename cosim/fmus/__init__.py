"""The project's FMUs: building them from the model code (:mod:`cosim.fmus.build`)."""
