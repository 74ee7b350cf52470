"""adt.registry: immutable, content-addressed model versions and audited aliases.

``Registry(root)`` keeps versions v1, v2, ... (an SQLite index plus artifact files named by
their sha256) and aliases such as ``production`` or ``site-<name>`` whose every move is kept.
It does not import torch.
"""

from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
from adt.registry.names import validate_alias, validate_file_name
from adt.registry.store import PAUSE_ENV, Registry

__all__ = [
    "PAUSE_ENV",
    "AliasMove",
    "ModelMetadata",
    "ModelVersion",
    "Registry",
    "validate_alias",
    "validate_file_name",
]
