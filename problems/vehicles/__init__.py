"""The vehicle library, installed with edsvs_opt as the package data ``edsvs_opt.vehicles``.

The TOML files (and SCHEMA.md, SOURCES.md) are data; this file only makes the folder a package, so
that ``importlib.resources`` finds it in a regular (non-editable) install. See ``pyproject.toml``.
"""
