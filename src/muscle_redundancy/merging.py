"""Deep merge of nested option tables, as configuration files, manifests and ``with_changes``
apply changes: a nested table is changed key by key, every other value is replaced."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any


def deep_merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``changes`` applied: where both hold a table (a mapping) under
    the same key, the tables are merged the same way; otherwise the changed value replaces the
    old one. An empty table replaces (clears) the old one: ``{"overrides": {}}`` removes every
    override, ``{"options": {}}`` every IPOPT option. Neither argument is modified."""
    out = copy.deepcopy(dict(base))
    for key, value in changes.items():
        if isinstance(value, Mapping) and value and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
