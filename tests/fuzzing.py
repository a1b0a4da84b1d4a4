"""What the hypothesis fuzz tests share: the places in a JSON document a mutation can hit."""

from __future__ import annotations

import copy
import json
from typing import Any, Callable

from hypothesis import strategies as st


def json_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) to a value of doc, the root's () first."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += json_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += json_paths(v, prefix + (i,))
    return out


@st.composite
def mutated_json(draw: Any, doc: dict[str, Any], values: Any, to_text: Callable[[Any], str] = json.dumps) -> str:
    """The text of `doc` after 1-3 random edits (values from `values` swapped in, deletions,
    additions, a doubled key), now and then cut short; `to_text` writes a document."""
    doc = copy.deepcopy(doc)
    doubled = ""
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(json_paths(doc)[1:]))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["replace", "replace", "delete", "add", "double"]))
        if op == "replace":
            parent[path[-1]] = draw(values)
        elif op == "delete" and (isinstance(parent, dict) or len(parent) > 1):
            del parent[path[-1]]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = draw(values)
        elif op == "add" and isinstance(parent, list):
            parent.append(draw(values))
        elif op == "double" and parent is doc and path[-1] in doc:
            doubled = f", {json.dumps(path[-1])}: {to_text(draw(values))}"
    text = to_text(doc)
    if doubled and text.endswith("}"):
        text = text[:-1] + doubled + "}"
    if draw(st.integers(0, 9)) == 7:  # now and then a damaged file (hypothesis favours 0: not that)
        text = text[: draw(st.integers(0, len(text) - 1))]
    return text
