"""Co-simulation of the sliding-mode neuro-controller: FMU shell, build, master, experiments, CLI."""

# The installed pythonfmu first: an FMU loaded into this process puts its resources/
# (with a bundled copy of pythonfmu that cannot build FMUs) on sys.path.
import pythonfmu as _pythonfmu  # noqa: F401
