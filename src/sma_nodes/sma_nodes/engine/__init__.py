"""How many runs are executed: a process pool, a Dask cluster behind the same interface, the
cost journal, and progress."""

