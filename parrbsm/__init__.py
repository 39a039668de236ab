"""parrbsm: explicit Rigid Body Spring Model for blocky systems (hybrid-type virtual work), MPI-parallel."""

__version__ = "0.1.0"


def open_results(path):
    """Read a run's HDF5 output into numpy arrays (see parrbsm.io.results.Results)."""
    from .io.results import Results
    return Results(path)
