"""Certificate paths in a zenoh configuration file are relative to that file's own folder.

``mua-nbv certs`` writes ``<role>.json5`` beside the certificates with bare file names (``ca.pem``), so
a certs folder copied to a robot works wherever it lands; zenoh itself would read a relative path
against the working directory, so ``resolve_tls_paths`` makes each relative one absolute against the
file's folder when the file is loaded. Absolute paths are left as they are.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: zenoh 1.x keys under transport/link/tls that hold a file path
TLS_PATH_KEYS = (
    "root_ca_certificate",
    "listen_certificate",
    "listen_private_key",
    "connect_certificate",
    "connect_private_key",
)


def resolve_tls_paths(config: Any, config_path: str | Path) -> None:
    """Rewrite each relative TLS file path of ``config`` (a ``zenoh.Config``) against the file's folder."""
    folder = Path(config_path).resolve().parent
    for name in TLS_PATH_KEYS:
        key = f"transport/link/tls/{name}"
        value = json.loads(config.get_json(key))
        if isinstance(value, str) and value and not Path(value).is_absolute():
            config.insert_json5(key, json.dumps(str(folder / value)))
