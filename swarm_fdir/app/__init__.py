"""The composition root: CLI, typed options, launcher, in-process harness, outputs, viewer helper,
the campaign runner and the Python API (re-exported by :mod:`swarm_fdir`)."""
