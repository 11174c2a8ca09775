"""What the routes do, kept out of the routes: one module per resource.

`sweeps` (a sweep's resource and status), `worker_states` (what the workers are doing),
`submission` (accepting a sweep), `tallies` (counts, intervals, verify, convergence,
sensitivity), `run_filters` (which runs a query selects) and `histories` (a run's stored
history). The
routers (slosh/app/routers) call these and return what they give.
"""
