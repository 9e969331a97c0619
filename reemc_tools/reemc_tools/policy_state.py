"""What the node's `/policy/state` payloads (JSON, one per state message) say, for the tools that
read them (the demo's summary, the preflight's report)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def transitions(states: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Distinct `last_transition`s seen on /policy/state, in time order."""
    out: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    for s in states:
        tr = s.get("last_transition")
        if not tr:
            continue
        key = (tr.get("from"), tr.get("to"), tr.get("at"))
        if key not in seen:
            seen.add(key)
            out.append(dict(tr))
    return sorted(out, key=lambda tr: float(tr.get("at") or 0.0))
