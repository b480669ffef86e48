"""The strict typed config loader, re-exported from ``mua_config`` (where it lives) for ``sim`` callers."""

from mua_config import ConfigFileError, from_mapping, load_toml, replace_from_mapping, to_dict

__all__ = ["ConfigFileError", "from_mapping", "load_toml", "replace_from_mapping", "to_dict"]
