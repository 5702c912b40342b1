"""Sound interval bounds through torch code: the networks and the problem's own ``f``, ``g``, ``l``.

A :class:`Box` is a tensor whose every entry is only known to lie in ``[lo, hi]`` (float64).
It is a ``torch.Tensor`` subclass that holds no data of its own: every torch function or tensor
method called on it runs a rule of this module on ``lo`` and ``hi`` instead (``__torch_function__``),
so unmodified problem code (``Problem.step``, ``target_margin``, ``safety_margin``) and the
networks (``nn.Linear``, the activations, the actors' tanh scaling) return Boxes that contain
every value the code can take on the input Box.

- shape operations (``movedim``, ``unbind``, ``stack``, ``cat``, indexing, ``expand``, ...) apply
  to both ends;
- monotone functions (``tanh``, ``exp``, ``clamp``, ``minimum``, ...) map the ends;
- the others have their own rule: products, ``abs``, even powers, ``sin`` / ``cos`` (the extrema
  inside the interval), ``hypot``, ``silu`` (its minimum), ``remainder`` (the whole period when
  the interval wraps), ``linear`` (centre and radius: ``c W^T + b``, ``r |W|^T``);
- comparisons give a :class:`Truth` (certainly and possibly true), and ``where`` on an uncertain
  one returns the hull of both branches.

Every result is widened outward by a few units in the last place (float64 rounding), so a bound
holds for the float64 evaluation of the same code. An operation without a rule raises
:class:`UnboundedOperation` naming it. Boxes made by :meth:`Box.inputs` also carry affine forms
(:mod:`.affine`), which keep the correlations that intervals, bounding each operation on its own,
lose; each result is the intersection of both.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F

SILU_ARGMIN = -1.2784645427610738  #: where x * sigmoid(x) is least (x = -1 - W(1/e))
_ULP = 4 * torch.finfo(torch.float64).eps


class UnboundedOperation(Exception):
    """A torch operation the bound engine has no rule for."""


def _widen(lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``[lo, hi]`` widened by a few float64 units in the last place (and 1e-300 near 0)."""
    pad_lo = lo.abs() * _ULP + 1e-300
    pad_hi = hi.abs() * _ULP + 1e-300
    return lo - pad_lo, hi + pad_hi


class Box(torch.Tensor):
    """Entries known to lie in ``[lo, hi]`` (``lo <= hi`` elementwise, float64, same shape)."""

    lo: torch.Tensor
    hi: torch.Tensor

    #: ``(c, G, r)`` when the entries are also known as affine forms ``c + G e ± r`` of the
    #: input's generators ``e`` in ``[-1, 1]^k`` (:mod:`.affine`), else ``None``
    aff: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None

    @staticmethod
    def __new__(cls, lo: torch.Tensor, hi: torch.Tensor | None = None, widen: bool = False, aff=None):
        lo = torch.as_tensor(lo, dtype=torch.float64)
        hi = lo if hi is None else torch.as_tensor(hi, dtype=torch.float64)
        lo, hi = torch.broadcast_tensors(lo, hi)
        if widen:
            lo, hi = _widen(lo, hi)
        box = torch.Tensor._make_wrapper_subclass(cls, lo.shape, dtype=torch.float64, device=lo.device)
        box.lo, box.hi, box.aff = lo, hi, aff
        return box

    @classmethod
    def affine(cls, c: torch.Tensor, G: torch.Tensor, r: torch.Tensor, lo=None, hi=None) -> Box:
        """The Box of the affine form ``c + G e ± r`` (intersected with ``[lo, hi]`` when given)."""
        radius = G.abs().sum(-1) + r
        a_lo, a_hi = _widen(c - radius, c + radius)
        if lo is not None:
            a_lo, a_hi = torch.maximum(a_lo, lo), torch.minimum(a_hi, hi)
        return cls(a_lo, a_hi, aff=(c, G, r))

    @classmethod
    def inputs(cls, *boxes: tuple[torch.Tensor, torch.Tensor]) -> tuple[Box, ...]:
        """Boxes ``(lower, upper)`` (``[..., n_i]`` each) as affine forms of generators of their own:
        entry ``j`` of box ``i`` is its centre plus its half-width times one generator, so every
        function of them keeps its first-order correlations (:mod:`.affine`)."""
        pairs = [
            torch.broadcast_tensors(torch.as_tensor(lo).double(), torch.as_tensor(hi).double())
            for lo, hi in boxes
        ]
        k = sum(lo.shape[-1] for lo, _ in pairs)
        out, start = [], 0
        for lo, hi in pairs:
            n = lo.shape[-1]
            G = torch.zeros(*lo.shape, k, dtype=torch.float64)
            G[..., range(n), range(start, start + n)] = (hi - lo) / 2
            out.append(cls.affine((lo + hi) / 2, G, torch.zeros_like(lo), lo, hi))
            start += n
        return tuple(out)

    def __repr__(self) -> str:  # torch's repr would read the (absent) data
        return f"Box(lo={self.lo}, hi={self.hi})"

    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        rule = RULES.get(func)
        if rule is None:
            if func in QUERIES:  # shape, dtype, ...: the same as a tensor of lo's shape
                return func(*(a.lo if isinstance(a, Box) else a for a in args), **kwargs)
            name = getattr(func, "__qualname__", None) or getattr(func, "__name__", repr(func))
            raise UnboundedOperation(
                f"the bound engine has no rule for torch operation {name!r}: code that uses it cannot "
                "be certified (ras_torchrl/verification/bounds.py lists the supported operations)"
            )
        with torch._C.DisableTorchFunctionSubclass():
            out = rule(*args, **kwargs)
            affine = AFFINE_RULES.get(func)
            if affine is not None and _all_affine(args, kwargs):
                forms = affine(*args, **kwargs)
                if forms is None:  # no affine rule for these inputs: the interval stands
                    return out
                if isinstance(out, tuple):
                    return tuple(Box.affine(*f, o.lo, o.hi) for f, o in zip(forms, out))
                return Box.affine(*forms, out.lo, out.hi)
            return out

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):
        """Reached only by an operation that ``__torch_function__`` did not see (a Box holds no data)."""
        raise UnboundedOperation(f"the bound engine cannot run {func} on a Box below torch's Python layer")


class Truth(torch.Tensor):
    """A comparison of Boxes: where it ``certain``-ly holds and where it ``possible``-y does."""

    certain: torch.Tensor
    possible: torch.Tensor

    @staticmethod
    def __new__(cls, certain: torch.Tensor, possible: torch.Tensor):
        certain, possible = torch.broadcast_tensors(torch.as_tensor(certain), torch.as_tensor(possible))
        truth = torch.Tensor._make_wrapper_subclass(
            cls, certain.shape, dtype=torch.bool, device=certain.device
        )
        truth.certain, truth.possible = certain, possible
        return truth

    def __repr__(self) -> str:
        return f"Truth(certain={self.certain}, possible={self.possible})"

    __torch_function__ = Box.__torch_function__
    __torch_dispatch__ = Box.__torch_dispatch__


def _truth(t) -> Truth:
    return t if isinstance(t, Truth) else Truth(torch.as_tensor(t), torch.as_tensor(t))


def logical_not(t):
    return Truth(~t.possible, ~t.certain)


def logical_and(a, b):
    a, b = _truth(a), _truth(b)
    return Truth(a.certain & b.certain, a.possible & b.possible)


def logical_or(a, b):
    a, b = _truth(a), _truth(b)
    return Truth(a.certain | b.certain, a.possible | b.possible)


# ----------------------------------------------------------------- helpers
def _all_affine(args, kwargs) -> bool:
    """Whether some argument is a Box, and every Box argument (in lists too) has an affine form."""
    flat = [*args, *kwargs.values()]
    flat += [t for a in flat if isinstance(a, (list, tuple)) for t in a]
    boxes = [a for a in flat if isinstance(a, Box)]
    return bool(boxes) and all(b.aff is not None for b in boxes)


def ends(x) -> tuple[torch.Tensor, torch.Tensor]:
    """``(lo, hi)`` of a Box, or of a constant (a tensor or a number, as float64)."""
    if isinstance(x, Box):
        return x.lo, x.hi
    t = torch.as_tensor(x, dtype=torch.float64) if not isinstance(x, torch.Tensor) else x.double()
    return t, t


def _both(op: Callable) -> Callable:
    """A shape operation: the same on both ends (constants pass through)."""

    def rule(x, *args, **kwargs):
        if isinstance(x, Truth):
            return Truth(op(x.certain, *args, **kwargs), op(x.possible, *args, **kwargs))
        lo, hi = ends(x)
        return Box(op(lo, *args, **kwargs), op(hi, *args, **kwargs))

    return rule


def _increasing(op: Callable) -> Callable:
    """Functions increasing in every entry: elementwise ones, and the reductions sum, mean, amin, amax."""

    def rule(x, *args, **kwargs):
        lo, hi = ends(x)
        return Box(op(lo, *args, **kwargs), op(hi, *args, **kwargs), widen=True)

    return rule


def _decreasing(op: Callable) -> Callable:
    def rule(x, *args, **kwargs):
        lo, hi = ends(x)
        return Box(op(hi, *args, **kwargs), op(lo, *args, **kwargs), widen=True)

    return rule


def _sequence(op: Callable) -> Callable:
    """``stack`` / ``cat`` of Boxes and tensors."""

    def rule(items, *args, **kwargs):
        pairs = [ends(t) for t in items]
        return Box(op([p[0] for p in pairs], *args, **kwargs), op([p[1] for p in pairs], *args, **kwargs))

    return rule


def _split(op: Callable) -> Callable:
    """``unbind`` / ``split`` / ``chunk``: a tuple of Boxes."""

    def rule(x, *args, **kwargs):
        lo, hi = ends(x)
        return tuple(Box(a, b) for a, b in zip(op(lo, *args, **kwargs), op(hi, *args, **kwargs)))

    return rule


# ----------------------------------------------------------------- arithmetic
def add(a, b, alpha=1):
    (al, ah), (bl, bh) = ends(a), ends(mul(b, alpha) if alpha != 1 else b)
    return Box(al + bl, ah + bh, widen=True)


def sub(a, b, alpha=1):
    (al, ah), (bl, bh) = ends(a), ends(mul(b, alpha) if alpha != 1 else b)
    return Box(al - bh, ah - bl, widen=True)


def rsub(a, b, alpha=1):
    return sub(b, a, alpha)


def mul(a, b):
    if a is b:  # x * x: a square, never negative
        return power(a, 2)
    (al, ah), (bl, bh) = ends(a), ends(b)
    products = torch.stack(torch.broadcast_tensors(al * bl, al * bh, ah * bl, ah * bh))
    return Box(products.amin(0), products.amax(0), widen=True)


def sqrt(x):
    """On the domain of sqrt: a lower end below 0 (an over-approximated square) counts as 0."""
    lo, hi = ends(x)
    return Box(torch.sqrt(lo.clamp(min=0)), torch.sqrt(hi.clamp(min=0)), widen=True)


def reciprocal(x):
    lo, hi = ends(x)
    spans_zero = (lo <= 0) & (hi >= 0)
    inf = torch.full_like(lo, math.inf)
    return Box(torch.where(spans_zero, -inf, 1 / hi), torch.where(spans_zero, inf, 1 / lo), widen=True)


def div(a, b, rounding_mode=None):
    if rounding_mode is not None:
        raise UnboundedOperation(
            f"the bound engine has no rule for division with rounding_mode={rounding_mode}"
        )
    return mul(a, reciprocal(b) if isinstance(b, Box) else 1 / ends(b)[0])


def rdiv(a, b):
    return div(b, a)


def neg(x):
    lo, hi = ends(x)
    return Box(-hi, -lo)


def absolute(x):
    lo, hi = ends(x)
    low = torch.where(lo >= 0, lo, torch.where(hi <= 0, -hi, torch.zeros_like(lo)))
    return Box(low, torch.maximum(lo.abs(), hi.abs()))


def power(x, exponent):
    if isinstance(exponent, Box) or not float(exponent).is_integer() or exponent < 0:
        if not isinstance(exponent, Box) and exponent > 0:  # x^p for x >= 0, increasing
            lo, hi = ends(x)
            return Box(lo.clamp(min=0) ** exponent, hi.clamp(min=0) ** exponent, widen=True)
        raise UnboundedOperation(
            f"the bound engine bounds x ** p for integer p >= 0 (or p > 0), got {exponent}"
        )
    p = int(exponent)
    if p % 2:
        return _increasing(torch.pow)(x, p)
    a = absolute(x)
    return Box(a.lo**p, a.hi**p, widen=True)


def square(x):
    return power(x, 2)


def minimum(a, b):
    (al, ah), (bl, bh) = ends(a), ends(b)
    return Box(torch.minimum(al, bl), torch.minimum(ah, bh))


def maximum(a, b):
    (al, ah), (bl, bh) = ends(a), ends(b)
    return Box(torch.maximum(al, bl), torch.maximum(ah, bh))


def clamp(x, min=None, max=None):  # noqa: A002 (torch's names)
    out = x
    if min is not None:
        out = maximum(out, min)
    if max is not None:
        out = minimum(out, max)
    return out if isinstance(out, Box) else Box(*ends(out))


def hypot(a, b):
    (al, ah), (bl, bh) = ends(absolute(a)), ends(absolute(b))
    return Box(torch.hypot(al, bl), torch.hypot(ah, bh), widen=True)


def sin(x):
    """The ends' values, and 1 / -1 where the interval holds a maximum / minimum of sin."""
    lo, hi = ends(x)
    k_max = torch.ceil((lo - math.pi / 2) / (2 * math.pi))  # first maximum at or after lo
    k_min = torch.ceil((lo + math.pi / 2) / (2 * math.pi))
    has_max = math.pi / 2 + 2 * math.pi * k_max <= hi
    has_min = -math.pi / 2 + 2 * math.pi * k_min <= hi
    s_lo, s_hi = torch.sin(lo), torch.sin(hi)
    low = torch.where(has_min, -torch.ones_like(lo), torch.minimum(s_lo, s_hi))
    high = torch.where(has_max, torch.ones_like(lo), torch.maximum(s_lo, s_hi))
    low, high = _widen(low, high)
    return Box(low.clamp(min=-1), high.clamp(max=1))


def cos(x):
    return sin(add(x, math.pi / 2))


def silu(x, inplace=False):
    lo, hi = ends(x)
    f = F.silu
    least = f(torch.tensor(SILU_ARGMIN, dtype=torch.float64))
    low = torch.where(hi <= SILU_ARGMIN, f(hi), torch.where(lo >= SILU_ARGMIN, f(lo), least))
    return Box(low, torch.maximum(f(lo), f(hi)), widen=True)


def remainder(x, m):
    """``x mod m`` for a constant ``m > 0``: a shift where the interval stays in one period, else
    the whole period ``[0, m]``."""
    if isinstance(m, Box) or float(m) <= 0:
        raise UnboundedOperation("the bound engine bounds remainder(x, m) for a constant m > 0 only")
    lo, hi = ends(x)
    k_lo, k_hi = torch.floor(lo / m), torch.floor(hi / m)
    same = k_lo == k_hi
    low = torch.where(same, lo - k_lo * m, torch.zeros_like(lo))
    high = torch.where(same, hi - k_lo * m, torch.full_like(hi, float(m)))
    low, high = _widen(low, high)
    return Box(low.clamp(min=0), high.clamp(max=float(m)))


def linear(x, weight, bias=None):
    """``x W^T + b`` in centre-radius form (exact for an interval input, up to rounding)."""
    lo, hi = ends(x)
    w = weight.double()
    c, r = (lo + hi) / 2, (hi - lo) / 2
    center = c @ w.T + (0 if bias is None else bias.double())
    radius = r @ w.abs().T
    slack = (c.abs() @ w.abs().T + radius) * (_ULP * w.shape[-1])
    return Box(center - radius - slack, center + radius + slack, widen=True)


def baddbmm(bias, x, weight, *, beta=1, alpha=1):
    """``bias + x @ weight`` batched (the critic ensembles' layers), centre-radius form."""
    if beta != 1 or alpha != 1:
        raise UnboundedOperation("the bound engine bounds baddbmm with beta = alpha = 1 only")
    lo, hi = ends(x)
    w = weight.double()
    c, r = (lo + hi) / 2, (hi - lo) / 2
    center, radius = torch.baddbmm(bias.double(), c, w), torch.bmm(r, w.abs())
    slack = (torch.bmm(c.abs(), w.abs()) + radius) * (_ULP * w.shape[-2])
    return Box(center - radius - slack, center + radius + slack, widen=True)


def where(cond, a, b):
    """``where`` on a constant condition, or on a :class:`Truth`: the hull where it is uncertain."""
    (al, ah), (bl, bh) = ends(a), ends(b)
    if not isinstance(cond, Truth):
        return Box(torch.where(cond, al, bl), torch.where(cond, ah, bh))
    low = torch.where(cond.certain, al, torch.where(cond.possible, torch.minimum(al, bl), bl))
    high = torch.where(cond.certain, ah, torch.where(cond.possible, torch.maximum(ah, bh), bh))
    return Box(low, high)


def _compare(greater: bool, strict: bool):
    """``a >= b`` (``greater``) or ``a <= b``, strict or not, as a :class:`Truth`."""

    def rule(a, b):
        (al, ah), (bl, bh) = ends(a), ends(b)
        if not greater:
            (al, ah), (bl, bh) = (bl, bh), (al, ah)
        if strict:
            return Truth(al > bh, ah > bl)
        return Truth(al >= bh, ah >= bl)

    return rule


def isfinite(x):
    lo, hi = ends(x)
    return torch.isfinite(lo) & torch.isfinite(hi)


def _constant_like(op: Callable) -> Callable:
    """``zeros_like`` and the like: a constant tensor of the Box's shape (float64)."""

    def rule(x, *args, **kwargs):
        kwargs.pop("dtype", None)
        return op(ends(x)[0], *args, **kwargs)

    return rule


def to(x, *args, **kwargs):
    """Stays a float64 Box whatever dtype is asked (bounds are float64); devices move."""
    lo, hi = ends(x)
    device = kwargs.get("device") or next((a for a in args if isinstance(a, (str, torch.device))), None)
    return Box(lo.to(device), hi.to(device)) if device is not None else Box(lo, hi)


T, TF = torch.Tensor, torch
SHAPE_OPS = {
    T.movedim: torch.movedim, TF.movedim: torch.movedim, T.unsqueeze: torch.unsqueeze,
    TF.unsqueeze: torch.unsqueeze, T.squeeze: torch.squeeze, TF.squeeze: torch.squeeze,
    T.reshape: T.reshape, TF.reshape: torch.reshape, T.view: T.view, T.expand: T.expand,
    T.expand_as: T.expand_as, T.broadcast_to: torch.broadcast_to, TF.broadcast_to: torch.broadcast_to,
    T.transpose: torch.transpose, TF.transpose: torch.transpose, T.permute: T.permute,
    TF.permute: torch.permute, T.flatten: torch.flatten, TF.flatten: torch.flatten,
    T.__getitem__: T.__getitem__, T.index_select: torch.index_select, TF.index_select: torch.index_select,
    T.clone: torch.clone, TF.clone: torch.clone, T.contiguous: T.contiguous, T.detach: T.detach,
    TF.detach: torch.detach, T.double: T.double, T.float: T.double,
}  # fmt: skip
RULES: dict = {
    **{f: _both(op) for f, op in SHAPE_OPS.items()},
    T.unbind: _split(torch.unbind), TF.unbind: _split(torch.unbind), T.split: _split(torch.split),
    TF.split: _split(torch.split), T.chunk: _split(torch.chunk), TF.chunk: _split(torch.chunk),
    TF.stack: _sequence(torch.stack), TF.cat: _sequence(torch.cat), TF.concat: _sequence(torch.cat),
    T.to: to, T.__add__: add, T.__radd__: add, TF.add: add, T.add: add, T.__sub__: sub,
    T.__rsub__: rsub, TF.sub: sub, T.sub: sub, TF.subtract: sub, T.__mul__: mul, T.__rmul__: mul,
    TF.mul: mul, T.mul: mul, TF.multiply: mul, T.__truediv__: div, T.__rtruediv__: rdiv, TF.div: div,
    T.div: div, TF.true_divide: div, TF.reciprocal: reciprocal, T.reciprocal: reciprocal,
    T.__neg__: neg, TF.neg: neg, T.neg: neg, TF.abs: absolute, T.abs: absolute, T.__abs__: absolute,
    T.__pow__: power, TF.pow: power, T.pow: power, TF.square: square, T.square: square,
    TF.minimum: minimum, T.minimum: minimum, TF.maximum: maximum, T.maximum: maximum,
    TF.clamp: clamp, T.clamp: clamp, TF.clip: clamp, T.clip: clamp, TF.hypot: hypot, T.hypot: hypot,
    TF.sqrt: sqrt, T.sqrt: sqrt, TF.sin: sin, T.sin: sin, TF.cos: cos, T.cos: cos,
    TF.remainder: remainder, T.remainder: remainder,
    T.__mod__: remainder, F.linear: linear, TF.baddbmm: baddbmm, TF.where: where, T.where: where,
    T.__ge__: _compare(True, False), TF.ge: _compare(True, False), T.__gt__: _compare(True, True),
    TF.gt: _compare(True, True), T.__le__: _compare(False, False), TF.le: _compare(False, False),
    T.__lt__: _compare(False, True), TF.lt: _compare(False, True), TF.isfinite: isfinite,
    T.ge: _compare(True, False), T.gt: _compare(True, True), T.le: _compare(False, False),
    T.lt: _compare(False, True), T.__invert__: logical_not, TF.logical_not: logical_not,
    T.__and__: logical_and, TF.logical_and: logical_and, T.__or__: logical_or, TF.logical_or: logical_or,
    F.silu: silu, TF.sum: _increasing(torch.sum), T.sum: _increasing(torch.sum),
    TF.mean: _increasing(torch.mean),
    T.mean: _increasing(torch.mean), TF.amin: _increasing(torch.amin), T.amin: _increasing(torch.amin),
    TF.amax: _increasing(torch.amax), T.amax: _increasing(torch.amax),
    **{f: _increasing(op) for op in (torch.tanh, torch.sigmoid, torch.exp, torch.log,
       torch.sinh, torch.asinh, torch.atan, torch.expm1, torch.log1p, torch.relu)
       for f in (getattr(TF, op.__name__), getattr(T, op.__name__))},
    F.relu: _increasing(torch.relu), F.elu: _increasing(F.elu), F.softplus: _increasing(F.softplus),
    F.leaky_relu: _increasing(F.leaky_relu), TF.arccos: _decreasing(torch.arccos),
    **{getattr(TF, f"{c}_like"): _constant_like(getattr(TF, f"{c}_like")) for c in ("zeros", "ones", "full")},
}  # fmt: skip
QUERIES = {
    T.shape.__get__, T.ndim.__get__, T.dtype.__get__, T.device.__get__, T.dim, T.size, T.numel,
    T.__len__, T.requires_grad.__get__, T.is_floating_point, T.layout.__get__,
}  # fmt: skip
#: ``func -> rule`` giving the result's affine form from affine inputs (filled by :mod:`.affine`)
AFFINE_RULES: dict = {}

from . import affine as _affine  # noqa: E402, F401  (registers the affine rules)
