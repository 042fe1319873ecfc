"""What the tests share: paths, constants, message builders and the helper processes (issue 24: each once)."""
