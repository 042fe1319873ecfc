"""The bench and the soak: what is timed, the per-step accounting, the probes (docs/speed.md)."""
