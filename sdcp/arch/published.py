"""The published ARCH-COMP times of the other tools, a table of facts with its source (published.json)."""

from __future__ import annotations

import json
from importlib import resources
from typing import Any


def published() -> dict[str, Any]:
    """{"source": text, "times": [{"benchmark", "instance", "tool", "time_s", "note"?}]}."""
    return json.loads((resources.files("sdcp.arch") / "published.json").read_text(encoding="utf-8"))


def best(benchmark: str, instance: str) -> dict[str, Any] | None:
    """The published entry of an instance, or None where the table has none (a benchmark not in it)."""
    for t in published()["times"]:
        if t["benchmark"] == benchmark and t["instance"] == instance:
            return t
    return None
