"""Shared fixtures come from the project's pytest plugin (``groundstation.pytest_plugin``),
which the package registers through the ``pytest11`` entry point; ``pytester`` tests it."""

pytest_plugins = ["pytester"]
