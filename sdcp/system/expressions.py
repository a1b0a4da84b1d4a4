"""The expression language of SYSTEM.json in numpy (the float64 simulator's reading: the same
text the engine parses), with Python's ast: + - * / ^ (as **), numbers, names, the functions
cos sin exp tanh sigmoid relu, and guards `a op b` with op in < <= > >=."""

from __future__ import annotations

import ast
from typing import Any, Callable

import numpy as np

from ..errors import InputError
from ..io import shown

_FUNCS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "cos": np.cos, "sin": np.sin, "exp": np.exp, "tanh": np.tanh,
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)), "relu": lambda x: np.maximum(x, 0.0),
}

_BIN = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_CMP = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal}


def _expression(text: Any, where: str) -> str:
    """An expression of the file: a string of ASCII (the engine's grammar). Checked here so that a
    character outside it is named whole, not as a byte of the engine's message."""
    if not isinstance(text, str):
        raise InputError(f"{where} must be an expression (a string), got {shown(text)}")
    for i, ch in enumerate(text):
        if not (" " <= ch <= "~" or ch in "\t\n\r"):
            raise InputError(f"{where}: the character {ch!r} (U+{ord(ch):04X}, position {i + 1}) is not allowed in an expression")
    return text


def _tree(text: str, what: str) -> ast.expr:
    if not isinstance(text, str) or len(text) > 100_000:
        raise InputError(f"{what}: an expression must be a string (at most 100,000 characters)")
    try:
        return ast.parse(text.replace("^", "**"), mode="eval").body
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise InputError(f"{what}: cannot read the expression {text[:60]!r}") from None


class Language:
    """How the update language's operations evaluate: numpy here, torch for the lower bound's
    search (sdcp.verify.adversarial.closed_loop): one compiler for both, so they read alike."""

    def __init__(self, funcs: dict[str, Callable], binops: dict[type, Callable], cmps: dict[type, Callable] | None = None,
                 cast: Callable[[Any], Any] | None = None, fail: Callable[[str], Exception] = InputError) -> None:
        self.funcs, self.binops, self.cmps, self.cast, self.fail = funcs, binops, cmps or {}, cast, fail

    def compile(self, node: ast.AST, names: set[str] | None, what: str, text: str) -> Callable[[dict], Any]:
        """A function of a name -> array environment for the parsed expression `node` (names: the
        ones it may read, None: any); a comparison only where `cmps` is given."""
        def build(node: ast.AST) -> Callable[[dict], Any]:
            if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
                c = float(node.value)
                return lambda env: c
            if isinstance(node, ast.Name):
                if names is not None and node.id not in names:
                    raise self.fail(f"{what}: unknown name {node.id!r} in {text!r}")
                name = node.id
                return lambda env: env[name]
            if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
                a = build(node.operand)
                return (lambda env: -a(env)) if isinstance(node.op, ast.USub) else a
            if isinstance(node, ast.BinOp) and type(node.op) in self.binops:
                op, a, b = self.binops[type(node.op)], build(node.left), build(node.right)
                return lambda env: op(a(env), b(env))
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in self.funcs and len(node.args) == 1
                    and not node.keywords):
                f, a, cast = self.funcs[node.func.id], build(node.args[0]), self.cast
                return (lambda env: f(cast(a(env)))) if cast else (lambda env: f(a(env)))
            if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in self.cmps:
                op, a, b = self.cmps[type(node.ops[0])], build(node.left), build(node.comparators[0])
                return lambda env: op(a(env), b(env))
            raise self.fail(f"{what}: {text!r}: only numbers, names, + - * / ^, and {', '.join(self.funcs)} can be simulated "
                            f"({ast.unparse(node)[:60]!r})")

        try:
            return build(node)
        except RecursionError:
            raise self.fail(f"{what}: the expression {text[:60]!r} is nested too deeply") from None


NUMPY = Language(_FUNCS, _BIN)


def _compile(text: str, names: set[str], what: str) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """A numpy function of the environment for an update expression (no interval constants: the
    plant is deterministic; perception noise enters through the measured quantities)."""
    return NUMPY.compile(_tree(text, what), names, what, text)


def _compile_guard(text: str, names: set[str], what: str) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    node = _tree(text, what)
    if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _CMP):
        raise InputError(f"{what}: a guard is one comparison with < <= > >=, got {text!r}")
    op = _CMP[type(node.ops[0])]
    left = _compile(ast.unparse(node.left), names, what)
    right = _compile(ast.unparse(node.comparators[0]), names, what)
    return lambda env: op(left(env), right(env))
