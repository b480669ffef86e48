"""Strict typed configuration shared by every package: frozen dataclasses overridden by TOML tables.

Standard library only and imports nothing of this project, so a service can load its config without
carrying the simulator.
"""

from mua_config.loader import ConfigFileError, from_mapping, load_toml, replace_from_mapping, to_dict

__all__ = ["ConfigFileError", "from_mapping", "load_toml", "replace_from_mapping", "to_dict"]
