"""Deep merge of nested option tables, as configuration files, manifests and ``with_changes``
apply changes: a nested table is changed key by key, every other value is replaced.

A *layer* is one set of changes over older ones (a trial of a manifest over its base
configuration, ``--set`` options over the configuration file, the arguments of
``with_changes``); :func:`merge_layer` applies one, and is what every such route uses.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

#: tables of the user's own keys (per-muscle overrides, IPOPT options), which an empty table
#: clears; an empty section of fixed fields (``[trials.settings]`` with everything commented
#: out) changes nothing
CLEARED_BY_AN_EMPTY_TABLE = frozenset({"overrides", "options"})

#: settings that give one thing two ways (the mesh by its number of intervals or by the length
#: of one), of which Settings refuses both at once: a layer that sets one of them (to a value,
#: not None) and does not name the other clears the other, so that a trial's mesh_interval_s
#: replaces its base's mesh_intervals; a layer setting both is left to be refused
ALTERNATIVE_SETTINGS = (("mesh_intervals", "mesh_interval_s"),)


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


def merge_layer(
    base: Mapping[str, Any], layer: Mapping[str, Any], settings_at: tuple[str, ...] = ()
) -> dict[str, Any]:
    """``deep_merge(base, layer)`` for a newer layer of changes over older ones, where in the
    settings table a layer setting one of :data:`ALTERNATIVE_SETTINGS` clears the other.

    ``settings_at`` is where the settings table lies: ``()`` when ``base`` and ``layer`` are
    settings themselves, ``("settings",)`` when they are trial configurations. Neither argument
    is modified."""
    merged = deep_merge(base, layer)
    given: Any = layer
    table: Any = merged
    for part in settings_at:
        given = given.get(part) if isinstance(given, Mapping) else None
        table = table.get(part) if isinstance(table, dict) else None
    if isinstance(given, Mapping) and isinstance(table, dict):
        for pair in ALTERNATIVE_SETTINGS:
            if len([key for key in pair if given.get(key) is not None]) == 1:
                for other in pair:
                    if other not in given:
                        table.pop(other, None)
    return merged


def nest_dotted_keys(flat: Mapping[str, Any]) -> dict[str, Any]:
    """One layer's dotted keys as nested tables: ``{"settings.solver.tolerance": 1e-4}`` ->
    ``{"settings": {"solver": {"tolerance": 1e-4}}}``; a table given beside dotted keys into it
    is merged with them. Raises ValueError when a dotted key goes through a key that the same
    layer gives a value that is not a table."""
    out: dict = {}
    for key, value in flat.items():
        parts = str(key).split(".")
        target = out
        for part in parts[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ValueError(f"{key!r}: {part!r} is not a table")
        if isinstance(value, Mapping) and isinstance(target.get(parts[-1]), dict):
            target[parts[-1]] = deep_merge(target, {parts[-1]: value})[parts[-1]]
        else:
            target[parts[-1]] = copy.deepcopy(value)
    return out


def steps_at_clearing_tables(changes: dict[str, Any]) -> list[dict[str, Any]]:
    """``changes`` cut, in their order, before and after each empty ``overrides`` or
    ``options`` table (which clears the old one: :data:`CLEARED_BY_AN_EMPTY_TABLE`), so
    that merging the steps one after the other clears first and then adds what follows."""
    steps: list[dict[str, Any]] = [{}]
    for key, value in changes.items():
        clears = (isinstance(value, Mapping) and not value
                  and str(key).split(".")[-1] in CLEARED_BY_AN_EMPTY_TABLE)
        if clears:
            steps += [{key: value}, {}]
        else:
            steps[-1][key] = value
    return [step for step in steps if step]
