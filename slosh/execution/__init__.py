"""Running claimed runs, whatever executes them: what a local worker process
(slosh.worker) and the Dask executor (slosh.executors.dask) share, below both.

- `compute`: one claim -> Outcome (the engine, the result encoding, the compute budget);
- `leases`: the claims' side of the store (`LeaseHolder`) and the process around it.
"""
