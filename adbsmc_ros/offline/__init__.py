"""The offline runners: the lockstep graph's objects in one process, no middleware (docs/architecture.md)."""
