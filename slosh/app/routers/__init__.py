"""One router per resource: presets, sweeps, runs, health."""
