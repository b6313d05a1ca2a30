"""Deep merge of nested option tables, as configuration files, manifests and ``with_changes``
apply changes: a nested table is changed key by key, every other value is replaced."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

#: tables of the user's own keys (per-muscle overrides, IPOPT options), which an empty table
#: clears; an empty section of fixed fields (``[trials.settings]`` with everything commented
#: out) changes nothing
CLEARED_BY_AN_EMPTY_TABLE = frozenset({"overrides", "options"})


def deep_merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``changes`` applied: where both hold a table (a mapping) under
    the same key, the tables are merged the same way; otherwise the changed value replaces the
    old one. An empty ``overrides`` or ``options`` table clears the old one (every override,
    every IPOPT option); any other empty table changes nothing. Neither argument is
    modified."""
    out = copy.deepcopy(dict(base))
    for key, value in changes.items():
        clears = isinstance(value, Mapping) and not value and key in CLEARED_BY_AN_EMPTY_TABLE
        if isinstance(value, Mapping) and not clears and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
