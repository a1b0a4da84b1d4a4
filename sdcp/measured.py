"""What a perception estimate measures: a linear expression of the true state.

A measured quantity is {"name": "y", "expr": "position"}: the estimate y is a guess of the value of
`expr` on the true state, and its error is |y - expr(state)|. Allowed expressions are linear
combinations of the state variables: terms joined by + and -, each term a variable name, a number,
or a number times a name (`2*x`, `x*2`, `0.5 * x - y + 1`). Names are identifiers
([A-Za-z_][A-Za-z0-9_]*); products of variables, functions and brackets are refused.
"""

from __future__ import annotations

import keyword
import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import InputError

NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[-+*]))")


@dataclass(frozen=True)
class Linear:
    """expr(state) = sum_i coef[i] * state[..., i] + const, over the given variables."""

    text: str
    coef: tuple[float, ...]
    const: float

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """Evaluate on states (..., n); a plain name returns that variable exactly (no rounding)."""
        out = np.zeros(states.shape[:-1])
        for i, c in enumerate(self.coef):
            if c:
                out = out + (states[..., i] if c == 1 else c * states[..., i])
        return out + self.const if self.const else out


def check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not NAME.match(name):
        raise InputError(f"{what} must be an identifier ([A-Za-z_][A-Za-z0-9_]*), got {name!r}")
    if keyword.iskeyword(name):  # expressions are read as Python's: `lambda + 1` is not a sum
        raise InputError(f"{what}: {name!r} is not a valid variable name (a reserved word of the expression language)")
    return name


def parse(text: str, variables: list[str] | tuple[str, ...]) -> Linear:
    """Parse a linear expression over `variables`; anything else raises InputError naming it."""
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"measured expression must be a non-empty string, got {text!r}")
    tokens, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            if text[pos:].strip() == "":
                break
            raise InputError(f"measured expression {text!r}: unexpected {text[pos:].strip()[:10]!r} (allowed: linear combinations of state variables)")
        tokens.append((m.lastgroup, m.group(m.lastgroup)))
        pos = m.end()
    coef = dict.fromkeys(variables, 0.0)
    const, i, sign = 0.0, 0, 1.0
    expect_term = True
    while i < len(tokens):
        kind, val = tokens[i]
        if expect_term:
            if kind == "op" and val in "+-":
                sign = sign * (-1.0 if val == "-" else 1.0)
                i += 1
                continue
            factor, name = 1.0, None
            if kind == "num":
                factor = float(val)
                i += 1
                if i < len(tokens) and tokens[i] == ("op", "*"):
                    if i + 1 >= len(tokens) or tokens[i + 1][0] != "name":
                        raise InputError(f"measured expression {text!r}: '*' must join a number and a variable name")
                    name, i = tokens[i + 1][1], i + 2
            elif kind == "name":
                name, i = val, i + 1
                if i < len(tokens) and tokens[i] == ("op", "*"):
                    if i + 1 >= len(tokens) or tokens[i + 1][0] != "num":
                        raise InputError(f"measured expression {text!r}: '*' must join a variable name and a number")
                    factor, i = float(tokens[i + 1][1]), i + 2
            else:
                raise InputError(f"measured expression {text!r}: expected a term, got {val!r}")
            if name is None:
                const += sign * factor
            elif name not in coef:
                raise InputError(f"measured expression {text!r}: unknown state variable {name!r} (variables: {', '.join(variables)})")
            else:
                coef[name] += sign * factor
            sign, expect_term = 1.0, False
        else:
            if kind != "op" or val not in "+-":
                raise InputError(f"measured expression {text!r}: expected + or - before {val!r} (allowed: linear combinations)")
            expect_term = True
        # the next token starts a term (its sign is read above)
    if expect_term:
        raise InputError(f"measured expression {text!r}: ends without a term")
    values = tuple(coef[v] for v in variables)
    if not all(math.isfinite(c) for c in values + (const,)):
        raise InputError(f"measured expression {text!r}: coefficients must be finite")
    return Linear(text, values, const)
