"""The wire and runtime layer: the schema, keys, transport, link model, lockstep buffer, security and
the one generic node shell every process runs (docs/architecture.md)."""
