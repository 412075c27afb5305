"""Partial evaluation of a float formula for one parameter set: the same functions, straight-line code.

The Python FMU steps with `models.stepper.substep` and `models.plant.algebraic` on floats.  Called as they
are, most of a step's cost is Python's function calls and attribute look-ups, not arithmetic.  `specialise`
runs such a function once on tracing values (`Traced`) with the parameters as plain floats:

* every operation on a traced value is recorded, in the order Python evaluates it;
* every operation on parameters alone is done at once, exactly as the plain call would do it;
* an operation repeated on the same operands is done once, and x * 1, x / 1 not at all (both exact);
* the recording becomes one Python function of the traced arguments, compiled with `compile()`.

The generated function performs the very same IEEE operations on the same operands, in the same order, as
the plain call, so it returns the same bits (tests/test_model.py checks this).  It is not a second copy of
any formula: it is generated from the one in `models/`, as the casadi C of the native FMUs is.

A formula that branches on a traced value (a comparison, `bool()`) cannot be traced: `specialise` raises
`NotTraceable` and the caller keeps the plain call.
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any, Callable, Dict, List

from . import backend


class NotTraceable(TypeError):
    """The function branches on a traced value (or uses an operation the tracer does not record)."""


class _Recording:
    """The statements of one trace and the constants they need."""

    def __init__(self) -> None:
        self.lines: List[str] = []
        self.constants: Dict[str, float] = {}
        self.seen: Dict[str, "Traced"] = {}

    def operand(self, v: Any) -> str:
        if isinstance(v, Traced):
            if v.rec is not self:
                raise NotTraceable("a value of another trace")
            return v.name
        if type(v) is bool or not isinstance(v, (int, float)):
            raise NotTraceable(f"an operand of type {type(v).__name__}")
        v = float(v) if type(v) is not int else v
        if isinstance(v, float) and not math.isfinite(v):
            name = f"k{len(self.constants)}"
            self.constants[name] = v
            return name
        return f"({v!r})"

    def emit(self, expr: str) -> "Traced":
        known = self.seen.get(expr)  # the same operation on the same operands: the same bits, computed once
        if known is not None:
            return known
        name = f"t{len(self.lines)}"
        self.lines.append(f"    {name} = {expr}")
        self.seen[expr] = value = Traced(self, name)
        return value


def _binary(op: str, reflected: bool = False) -> Callable:
    def method(self: "Traced", other: Any) -> "Traced":
        a, b = (other, self) if reflected else (self, other)
        # x * 1 and x / 1 are x exactly in IEEE arithmetic (any x, also -0, inf and NaN)
        if op in "*/" and type(b) is float and b == 1.0:
            return a  # a is the traced one
        if op == "*" and type(a) is float and a == 1.0:
            return b
        return self.rec.emit(f"{self.rec.operand(a)} {op} {self.rec.operand(b)}")
    return method


class Traced:
    """A value the function under trace computes from its traced arguments."""

    __slots__ = ("rec", "name")
    TRACE_OPS: SimpleNamespace

    def __init__(self, rec: _Recording, name: str) -> None:
        self.rec, self.name = rec, name

    __add__, __radd__ = _binary("+"), _binary("+", True)
    __sub__, __rsub__ = _binary("-"), _binary("-", True)
    __mul__, __rmul__ = _binary("*"), _binary("*", True)
    __truediv__, __rtruediv__ = _binary("/"), _binary("/", True)
    __pow__, __rpow__ = _binary("**"), _binary("**", True)

    def __neg__(self) -> "Traced":
        return self.rec.emit(f"-{self.name}")

    def __pos__(self) -> "Traced":
        return self

    def __abs__(self) -> "Traced":
        return self.rec.emit(f"abs({self.name})")

    def _refuse(self, *args: Any) -> Any:
        raise NotTraceable("the function branches on a traced value")

    __bool__ = __lt__ = __le__ = __gt__ = __ge__ = __eq__ = __ne__ = __float__ = __index__ = _refuse
    __hash__ = None  # type: ignore[assignment]


def _trace_op(name: str) -> Callable:
    def op(*args: Any) -> Any:
        traced = [a for a in args if isinstance(a, Traced)]
        if not traced:
            return getattr(backend.MATH, name)(*args)
        rec = traced[0].rec
        return rec.emit(f"_M.{name}({', '.join(rec.operand(a) for a in args)})")
    return op


# the elementary operations of models.backend on traced values: recorded as calls of the float ones
TRACE = SimpleNamespace(name="trace", **{k: _trace_op(k) for k in vars(backend.MATH) if k != "name"})
Traced.TRACE_OPS = TRACE  # what models.backend.ops answers for a traced argument


def specialise(fn: Callable[..., Any], n_args: int, *fixed: Any) -> Callable[..., tuple]:
    """fn(*traced, *fixed) as straight-line code of its n_args traced arguments; returns a flat tuple.

    fn must return a float, a traced value or a (nested) sequence of them.
    """
    rec = _Recording()
    args = [Traced(rec, f"a{k}") for k in range(n_args)]
    out = fn(*args, *fixed)
    flat: List[Any] = []

    def flatten(v: Any) -> None:
        if isinstance(v, (tuple, list)):
            for item in v:
                flatten(item)
        else:
            flat.append(v)

    flatten(out)
    ret = ", ".join(rec.operand(v) for v in flat)
    source = "\n".join([f"def specialised({', '.join(a.name for a in args)}):", *rec.lines, f"    return ({ret},)", ""])
    namespace: Dict[str, Any] = {"_M": backend.MATH, **rec.constants}
    exec(compile(source, f"<specialised {getattr(fn, '__name__', 'fn')}>", "exec"), namespace)
    specialised = namespace["specialised"]
    specialised.source = source
    return specialised

