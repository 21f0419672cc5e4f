"""The daemon's configuration: the schema (frozen dataclasses, validated on load) in
:mod:`foveate.daemon.config.schema` and the built-in default rig in ``default.toml``.

``python -m foveate.daemon.config`` prints the key reference (``docs/config.md``).
"""
