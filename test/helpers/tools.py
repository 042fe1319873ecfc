"""The repository's tools/ scripts as modules (they are not a package): ``load_tool("parameter_docs")``."""
import importlib.util
import os

from helpers.paths import REPO


def load_tool(name: str):
    """tools/<name>.py imported by path, so a test exercises the script a user runs."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(REPO, "tools", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
