"""A System's closed loop in torch: the search's batched, differentiable roll-out.

What:   `TorchLoop(system, bounds).run(x0, scale, relative, steps)` evaluates the SYSTEM.json closed
        loop (`sdcp.system.System`) on a batch in float64 torch, in the order `System.simulate` does:
        at step k the perceived quantity q is expr_q(x_k) + s_kq e_q(x_k, k) (e: `noise.eta_torch`, the
        bound at the true state), the controller reads its input expressions, then the outputs'
        post-processing and saturation, the update items (assignments; jumps whose right-hand sides
        see the values before the reset) and the absorbing goal act. `relative[b] = i` multiplies row
        b's scales by the sign of state variable i at each step (-1: as given).
        The update language is compiled here from the expressions' text with Python's ast, once per
        System, into torch operations (autograd follows everything but the piecewise constant bound).
Limits: a system with a flow (ODEs, integrated by scipy) or an operation torch is not given here
        raises `NotDifferentiable`; the search then uses the float64 simulator and finite differences.
Sound:  nothing here is reported: every number the search keeps is replayed by `System.simulate`.
"""

from __future__ import annotations

import ast
import operator
from typing import Any, Callable, Sequence

from ...conformal.bounds import Bounds
from ...measured import parse
from .noise import eta_torch


class NotDifferentiable(Exception):
    """The closed loop has a part this torch evaluation does not follow (the reason is the message)."""


def _funcs() -> dict[str, Callable[[Any], Any]]:
    import torch

    # the same formulas as the simulator's numpy functions (sdcp.system), so values agree to the bit
    return {"cos": torch.cos, "sin": torch.sin, "exp": torch.exp, "tanh": torch.tanh,
            "sigmoid": lambda x: 1.0 / (1.0 + torch.exp(-x)), "relu": lambda x: torch.clamp(x, min=0.0)}


_BIN = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv, ast.Pow: operator.pow}
_CMP = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge}


def _tree(text: str) -> ast.expr:
    try:
        return ast.parse(text.replace("^", "**"), mode="eval").body  # the problem format's power is ^
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise NotDifferentiable(f"cannot read the expression {text[:60]!r}") from None


def compile_torch(text: str) -> Callable[[dict[str, Any]], Any]:
    """A function of a name -> tensor environment for one expression of the update language (the
    simulator's compiler, sdcp.system.expressions.Language, with torch's operations)."""
    import torch

    from ...system.expressions import Language

    lang = Language(_funcs(), _BIN, _CMP, cast=lambda v: torch.as_tensor(v, dtype=torch.float64), fail=NotDifferentiable)
    return lang.compile(_tree(text), None, "", text)


class TorchLoop:
    """The closed loop of one System under per-quantity bounds, compiled once."""

    def __init__(self, system: Any, bounds: Sequence[Bounds]):
        if getattr(system, "flow", None) is not None:
            raise NotDifferentiable("the plant has a flow (ODEs integrated by scipy)")
        self.variables = tuple(system.variables)
        self.bounds = list(bounds)
        self.columns = [q if b.kind == "partition" and b.eta.shape[1] > 1 else 0 for q, b in enumerate(self.bounds)]
        self.measured = [(q["name"], parse(q["expr"], self.variables)) for q in system.measured]
        self.inputs = [compile_torch(e) for e in system.inputs]
        outputs = getattr(system, "outputs", None) or ()
        self.outputs = [(o.name, float(o.scale), float(o.offset), o.saturation) for o in outputs] or [(system.output, 1.0, 0.0, system.saturation)]
        self.items: list[tuple[str, Any]] = []
        for it in system.update:
            if it.kind == "assign":
                self.items.append(("assign", (it.target, compile_torch(it.expr))))
            else:
                self.items.append(("jump", (compile_torch(it.expr), [(v, compile_torch(e)) for v, e in it.resets])))
        self.goal = compile_torch(system.goal) if system.goal else None
        self.controller = system.controller
        self._module = None

    def _network(self, x: Any) -> Any:
        """(B, outputs) of the controller network."""
        if len(self.outputs) == 1:
            return self.controller.torch_forward(x)[:, None]
        if self._module is None:
            self._module = self.controller.to_torch_module()
        return self._module(x)

    def run(self, x0: Any, scale: Any, relative: Any, steps: int) -> tuple[Any, Any]:
        """x0 (B, n), scale (B, T, m) in [-1, 1], relative (B,) int or None -> states (B, T+1, n) and the
        scales applied (B, T, m) (after the relative signs: rerunning with those, relative None, is the same run)."""
        import torch

        B = x0.shape[0]
        x = x0
        at_goal = torch.zeros(B, dtype=torch.bool)
        states, applied = [x], []
        for k in range(steps):
            s = scale[:, k]
            if relative is not None:
                ref = x.detach()[torch.arange(B), relative.clamp(min=0)]
                sign = torch.where(ref < 0, -1.0, 1.0).to(x.dtype)[:, None]
                s = torch.where((relative >= 0)[:, None], s * sign, s)
            env = {v: x[:, i] for i, v in enumerate(self.variables)}
            for q, (name, lin) in enumerate(self.measured):
                e = eta_torch(self.bounds[q], x, k, self.variables, self.columns[q])
                value = torch.zeros(B, dtype=x.dtype)
                for i, c in enumerate(lin.coef):  # Linear's own order of operations
                    if c:
                        value = value + (x[:, i] if c == 1 else c * x[:, i])
                env[name] = (value + lin.const if lin.const else value) + e * s[:, q]
            raw = self._network(torch.stack([_batch(f(env), B) for f in self.inputs], dim=-1))
            for j, (name, sc, off, sat) in enumerate(self.outputs):
                u = raw[:, j] if (sc, off) == (1.0, 0.0) else sc * raw[:, j] + off
                env[name] = torch.clamp(u, *sat) if sat is not None else u
            for kind, payload in self.items:
                if kind == "assign":
                    target, f = payload
                    env[target] = _batch(f(env), B)
                else:  # every right-hand side sees the values before the reset
                    guard, resets = payload
                    g = _batch(guard(env), B)
                    new = [(v, f(env)) for v, f in resets]
                    for v, val in new:
                        env[v] = torch.where(g, _batch(val, B), env[v])
            nxt = torch.where(at_goal[:, None], x, torch.stack([env[v] for v in self.variables], dim=-1))  # the goal is absorbing
            if self.goal is not None:
                at_goal = at_goal | (~at_goal & _batch(self.goal({**env, **{v: nxt[:, i] for i, v in enumerate(self.variables)}}), B))
            x = nxt
            states.append(x)
            applied.append(s)
        m = scale.shape[2]
        return torch.stack(states, dim=1), (torch.stack(applied, dim=1) if applied else scale.new_zeros((B, 0, m)))


def _batch(value: Any, B: int) -> Any:
    """A value of the environment as a (B,) tensor (an expression may be a constant)."""
    import torch

    if torch.is_tensor(value):
        return value.expand(B) if value.dim() == 0 else value
    return torch.full((B,), value, dtype=torch.float64) if not isinstance(value, bool) else torch.full((B,), value)
