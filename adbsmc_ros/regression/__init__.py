"""The regression tools: the golden bags and their check, the replay of a bag (docs/testing.md)."""
