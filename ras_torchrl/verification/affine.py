"""Affine forms for :class:`~.bounds.Box`: first-order correlations through the code.

An entry is ``c + G e ± r``: a centre, its coefficients ``G [..., k]`` on the input's generators
``e`` in ``[-1, 1]^k`` (:meth:`Box.inputs`) and a radius ``r`` for everything else. Linear maps
are exact on such forms (``linear``, sums, products by constants, shape operations), so the value
of a network keeps its dependence on the input instead of the widths of every layer adding up.
Other operations are linearised soundly:

- smooth ``f`` (tanh, sigmoid, silu, sin, cos, exp, sinh) by the mean value theorem on the
  entry's range ``[m - R, m + R]``: ``f(x) = f(m) + s (x - m) ± (s_hi - s_lo) / 2 R`` with
  ``s = (s_lo + s_hi) / 2`` and ``[s_lo, s_hi]`` an interval bound of ``f'`` on that range;
- ``relu`` by the zonotope relaxation (slope ``u / (u - l)``, offset and radius ``-l u / (2 (u - l))``
  where the sign is not decided); ``abs(x) = 2 relu(x) - x``, ``max(a, b) = b + relu(a - b)``,
  ``min(a, b) = a - relu(a - b)``, ``clamp`` from those;
- products of two forms: the cross term goes into the radius;
- ``where`` on an undecided condition: the mean of both forms, with half their difference added
  to the radius.

An operation without an affine rule drops the form (its result is an interval only); every
result is also intersected with the interval rule's, so a Box is never wider than interval
arithmetic gives. Rounding: each radius grows by a few units in the last place.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from . import bounds as B

_ULP = B._ULP


def _k(*xs) -> int:
    for x in xs:
        if isinstance(x, B.Box):
            return x.aff[1].shape[-1]
        if isinstance(x, (list, tuple)):
            for t in x:
                if isinstance(t, B.Box):
                    return t.aff[1].shape[-1]
    raise ValueError("no affine Box among the arguments")


def form(x, k: int):
    """``(c, G, r)`` of a Box, or of a constant (no generators, no radius)."""
    if isinstance(x, B.Box):
        return x.aff
    c = torch.as_tensor(x, dtype=torch.float64) if not isinstance(x, torch.Tensor) else x.double()
    return c, torch.zeros(*c.shape, k, dtype=torch.float64), torch.zeros_like(c)


def _expand(c, G, r, shape):
    shape = torch.Size(shape)
    lead = len(shape) - c.ndim
    c, G, r = (
        c.reshape((1,) * lead + c.shape),
        G.reshape((1,) * lead + G.shape),
        r.reshape((1,) * lead + r.shape),
    )
    return c.expand(shape), G.expand(*shape, G.shape[-1]), r.expand(shape)


def _slack(c, G, r, terms: int = 1):
    return c, G, r + (c.abs() + G.abs().sum(-1) + r) * (_ULP * terms)


def _g(d: int) -> int:
    """A value dimension as a dimension of ``G`` (which has the generators last)."""
    return d - 1 if d < 0 else d


def _sizes(args) -> tuple:
    return (
        tuple(args[0]) if len(args) == 1 and isinstance(args[0], (tuple, list, torch.Size)) else tuple(args)
    )


# ----------------------------------------------------------------- shape operations
def movedim(x, source, destination):
    c, G, r = x.aff
    src = [_g(d) for d in source] if isinstance(source, (tuple, list)) else _g(source)
    dst = [_g(d) for d in destination] if isinstance(destination, (tuple, list)) else _g(destination)
    return c.movedim(source, destination), G.movedim(src, dst), r.movedim(source, destination)


def unsqueeze(x, dim):
    c, G, r = x.aff
    return c.unsqueeze(dim), G.unsqueeze(_g(dim)), r.unsqueeze(dim)


def squeeze(x, dim=None):
    c, G, r = x.aff
    dims = [d for d in range(c.ndim) if c.shape[d] == 1] if dim is None else [dim % c.ndim]
    for d in sorted(dims, reverse=True):
        c, G, r = c.squeeze(d), G.squeeze(d), r.squeeze(d)
    return c, G, r


def reshape(x, *shape):
    c, G, r = x.aff
    shape = _sizes(shape)
    c2 = c.reshape(shape)
    return c2, G.reshape(*c2.shape, G.shape[-1]), r.reshape(shape)


def expand(x, *sizes):
    c, G, r = x.aff
    c2 = c.expand(*_sizes(sizes))
    return _expand(c, G, r, c2.shape)


def expand_as(x, other):
    return expand(x, *other.shape)


def transpose(x, dim0, dim1):
    c, G, r = x.aff
    return c.transpose(dim0, dim1), G.transpose(_g(dim0), _g(dim1)), r.transpose(dim0, dim1)


def permute(x, *dims):
    c, G, r = x.aff
    dims = [d % c.ndim for d in _sizes(dims)]
    return c.permute(dims), G.permute(*dims, c.ndim), r.permute(dims)


def flatten(x, start_dim=0, end_dim=-1):
    c, G, r = x.aff
    s, e = start_dim % c.ndim, end_dim % c.ndim
    return c.flatten(s, e), G.flatten(s, e), r.flatten(s, e)


def getitem(x, index):
    c, G, r = x.aff
    idx = index if isinstance(index, tuple) else (index,)
    if Ellipsis not in idx:
        idx = (*idx, Ellipsis)
    return c[index], G[(*idx, slice(None))], r[index]


def index_select(x, dim, index):
    c, G, r = x.aff
    return c.index_select(dim, index), G.index_select(_g(dim) % G.ndim, index), r.index_select(dim, index)


def identity(x, *args, **kwargs):
    return x.aff


def unbind(x, dim=0):
    c, G, r = x.aff
    return list(zip(c.unbind(dim), G.unbind(_g(dim) % G.ndim), r.unbind(dim)))


def split(x, size, dim=0):
    c, G, r = x.aff
    return list(zip(c.split(size, dim), G.split(size, _g(dim) % G.ndim), r.split(size, dim)))


def chunk(x, chunks, dim=0):
    c, G, r = x.aff
    return list(zip(c.chunk(chunks, dim), G.chunk(chunks, _g(dim) % G.ndim), r.chunk(chunks, dim)))


def _join(op):
    """``stack`` / ``cat``: the generators stay last."""

    def rule(items, dim=0):
        k = _k(items)
        forms = [form(t, k) for t in items]
        return tuple(op([f[i] for f in forms], _g(dim) if i == 1 else dim) for i in range(3))

    return rule


# ----------------------------------------------------------------- arithmetic
def _binary(a, b):
    k = _k(a, b)
    fa, fb = form(a, k), form(b, k)
    shape = torch.broadcast_shapes(fa[0].shape, fb[0].shape)
    return _expand(*fa, shape), _expand(*fb, shape)


def add(a, b, alpha=1):
    (ca, Ga, ra), (cb, Gb, rb) = _binary(a, b)
    return _slack(ca + alpha * cb, Ga + alpha * Gb, ra + abs(alpha) * rb, 2)


def sub(a, b, alpha=1):
    return add(a, b, -alpha)


def rsub(a, b, alpha=1):
    return add(b, a, -alpha)


def neg(x):
    c, G, r = x.aff
    return -c, -G, r


def mul(a, b):
    (ca, Ga, ra), (cb, Gb, rb) = _binary(a, b)
    cross = (Ga.abs().sum(-1) + ra) * (Gb.abs().sum(-1) + rb)
    return _slack(ca * cb, ca[..., None] * Gb + cb[..., None] * Ga, ca.abs() * rb + cb.abs() * ra + cross, 3)


def div(a, b, rounding_mode=None):
    if isinstance(b, B.Box):  # a quotient of two forms: no affine rule (interval only)
        raise _NoForm
    return mul(a, 1 / B.ends(b)[0])


def linear(x, weight, bias=None):
    c, G, r = x.aff
    w = weight.double()
    c2 = c @ w.T + (0 if bias is None else bias.double())
    return _slack(c2, torch.einsum("...ik,oi->...ok", G, w), r @ w.abs().T, w.shape[-1])


def _relu_form(c, G, r):
    radius = G.abs().sum(-1) + r
    lo, hi = c - radius, c + radius
    span = (lo < 0) & (hi > 0)
    slope = torch.where(
        hi <= 0, torch.zeros_like(c), torch.where(span, hi / (hi - lo).clamp(min=1e-300), torch.ones_like(c))
    )
    offset = torch.where(span, -lo * slope / 2, torch.zeros_like(c))
    return _slack(slope * c + offset, slope[..., None] * G, slope * r + offset, 3)


def relu(x, inplace=False):
    return _relu_form(*x.aff)


def absolute(x):
    c, G, r = x.aff
    rc, rG, rr = _relu_form(c, G, r)
    return _slack(2 * rc - c, 2 * rG - G, 2 * rr + r, 2)


def maximum(a, b):
    (ca, Ga, ra), (cb, Gb, rb) = _binary(a, b)
    dc, dG, dr = _relu_form(ca - cb, Ga - Gb, ra + rb)
    return _slack(cb + dc, Gb + dG, rb + dr, 2)


def minimum(a, b):
    (ca, Ga, ra), (cb, Gb, rb) = _binary(a, b)
    dc, dG, dr = _relu_form(ca - cb, Ga - Gb, ra + rb)
    return _slack(ca - dc, Ga - dG, ra + dr, 2)


def clamp(x, min=None, max=None):  # noqa: A002 (torch's names)
    out = x
    if min is not None:
        out = B.Box.affine(*maximum(out, min), None, None)
    if max is not None:
        out = B.Box.affine(*minimum(out, max), None, None)
    return out.aff


def where(cond, a, b):
    (ca, Ga, ra), (cb, Gb, rb) = _binary(a, b)
    certain, possible = (cond, cond) if not isinstance(cond, B.Truth) else (cond.certain, cond.possible)
    shape = torch.broadcast_shapes(ca.shape, certain.shape)
    certain, possible = certain.expand(shape), possible.expand(shape)
    (ca, Ga, ra), (cb, Gb, rb) = _expand(ca, Ga, ra, shape), _expand(cb, Gb, rb, shape)
    undecided = possible & ~certain
    join_r = torch.maximum(ra, rb) + (ca - cb).abs() / 2 + (Ga - Gb).abs().sum(-1) / 2
    c = torch.where(certain, ca, torch.where(undecided, (ca + cb) / 2, cb))
    G = torch.where(certain[..., None], Ga, torch.where(undecided[..., None], (Ga + Gb) / 2, Gb))
    return _slack(c, G, torch.where(certain, ra, torch.where(undecided, join_r, rb)))


def reduce_sum(x, dim=None, keepdim=False):
    c, G, r = x.aff
    if dim is None:
        dims = list(range(c.ndim))
    else:
        dims = [d % c.ndim for d in (dim if isinstance(dim, (tuple, list)) else [dim])]
    return _slack(c.sum(dims, keepdim), G.sum(dims, keepdim), r.sum(dims, keepdim), c.numel())


def remainder(x, m):
    """A shift by whole periods where an entry's range does not wrap; where it does, the whole
    period ``m / 2 ± m / 2`` (no generators)."""
    if isinstance(m, B.Box):
        raise _NoForm
    k_lo, k_hi = torch.floor(x.lo / m), torch.floor(x.hi / m)
    c, G, r = x.aff
    same = k_lo == k_hi
    c = torch.where(same, c - k_lo * m, torch.full_like(c, m / 2))
    G = torch.where(same[..., None], G, torch.zeros_like(G))
    r = torch.where(same, r, torch.full_like(r, m / 2))
    return _slack(c, G, r, 2)


def square(x):
    return mul(x, x)


def power(x, exponent):
    if isinstance(exponent, B.Box) or exponent != 2:
        raise _NoForm
    return mul(x, x)


# ----------------------------------------------------------------- smooth functions
def _mean_value(f, derivative):
    """``f(x) = f(m) + s (x - m) ± (s_hi - s_lo) / 2 R`` on the range ``[m - R, m + R]`` of ``x``."""

    def rule(x, *args, **kwargs):
        c, G, r = x.aff
        m, R = (x.lo + x.hi) / 2, (x.hi - x.lo) / 2
        d = derivative(B.Box(x.lo, x.hi))
        s = (d.lo + d.hi) / 2
        err = (d.hi - d.lo) / 2 * R
        return _slack(f(m) + s * (c - m), s[..., None] * G, s.abs() * r + err, 4)

    return rule


def _d_tanh(x):
    return B.sub(1.0, B.square(B._increasing(torch.tanh)(x)))


def _d_sigmoid(x):
    s = B._increasing(torch.sigmoid)(x)
    return B.mul(s, B.sub(1.0, s))


def _d_silu(x):
    s = B._increasing(torch.sigmoid)(x)
    return B.add(s, B.mul(B.mul(x, s), B.sub(1.0, s)))


def _d_sinh(x):
    e = B._increasing(torch.exp)(x)
    return B.mul(B.add(e, B.reciprocal(e)), 0.5)


def _d_sqrt(x):
    """``1 / (2 sqrt(x))`` on ``[lo, hi]``; no form where the range reaches 0 (the slope is unbounded)."""
    if bool((x.lo <= 0).any()):
        raise _NoForm
    return B.Box(0.5 / torch.sqrt(x.hi), 0.5 / torch.sqrt(x.lo), widen=True)


def hypot(a, b):
    """``sqrt(a^2 + b^2)`` from the forms of the squares, on the interval of the sum."""
    squares = add(B.Box.affine(*mul(a, a)), B.Box.affine(*mul(b, b)))
    return _mean_value(torch.sqrt, _d_sqrt)(B.Box.affine(*squares, *B.ends(B.add(B.square(a), B.square(b)))))


class _NoForm(Exception):
    """An operation whose inputs have no affine rule here: the result is an interval only."""


def _guard(rule):
    def guarded(*args, **kwargs):
        try:
            return rule(*args, **kwargs)
        except _NoForm:
            return None

    return guarded


T, TF = torch.Tensor, torch
_RULES = {
    T.movedim: movedim, TF.movedim: movedim, T.unsqueeze: unsqueeze, TF.unsqueeze: unsqueeze,
    T.squeeze: squeeze, TF.squeeze: squeeze, T.reshape: reshape, TF.reshape: reshape, T.view: reshape,
    T.expand: expand, T.expand_as: expand_as, T.broadcast_to: expand, TF.broadcast_to: expand,
    T.transpose: transpose, TF.transpose: transpose, T.permute: permute, TF.permute: permute,
    T.flatten: flatten, TF.flatten: flatten, T.__getitem__: getitem, T.index_select: index_select,
    TF.index_select: index_select, T.clone: identity, TF.clone: identity, T.contiguous: identity,
    T.detach: identity, TF.detach: identity, T.double: identity, T.float: identity, T.to: identity,
    T.unbind: unbind, TF.unbind: unbind, T.split: split, TF.split: split, T.chunk: chunk,
    TF.chunk: chunk, TF.stack: _join(torch.stack), TF.cat: _join(torch.cat), TF.concat: _join(torch.cat),
    T.__add__: add, T.__radd__: add, TF.add: add, T.add: add, T.__sub__: sub, T.__rsub__: rsub,
    TF.sub: sub, T.sub: sub, TF.subtract: sub, T.__mul__: mul, T.__rmul__: mul, TF.mul: mul, T.mul: mul,
    TF.multiply: mul, T.__truediv__: div, TF.div: div, T.div: div, TF.true_divide: div, T.__neg__: neg,
    TF.neg: neg, T.neg: neg, TF.abs: absolute, T.abs: absolute, T.__abs__: absolute, TF.square: square,
    T.square: square, T.__pow__: power, TF.pow: power, T.pow: power, TF.minimum: minimum,
    T.minimum: minimum, TF.maximum: maximum, T.maximum: maximum, TF.clamp: clamp, T.clamp: clamp,
    TF.clip: clamp, T.clip: clamp, F.linear: linear, TF.where: where, T.where: where, TF.relu: relu,
    T.relu: relu, F.relu: relu, TF.sum: reduce_sum, T.sum: reduce_sum, TF.remainder: remainder,
    T.remainder: remainder, T.__mod__: remainder, TF.hypot: hypot, T.hypot: hypot,
    TF.sqrt: _mean_value(torch.sqrt, _d_sqrt), T.sqrt: _mean_value(torch.sqrt, _d_sqrt),
    TF.tanh: _mean_value(torch.tanh, _d_tanh), T.tanh: _mean_value(torch.tanh, _d_tanh),
    TF.sigmoid: _mean_value(torch.sigmoid, _d_sigmoid), T.sigmoid: _mean_value(torch.sigmoid, _d_sigmoid),
    F.silu: _mean_value(F.silu, _d_silu), TF.sin: _mean_value(torch.sin, B.cos),
    T.sin: _mean_value(torch.sin, B.cos), TF.cos: _mean_value(torch.cos, lambda x: B.neg(B.sin(x))),
    T.cos: _mean_value(torch.cos, lambda x: B.neg(B.sin(x))),
    TF.exp: _mean_value(torch.exp, B._increasing(torch.exp)),
    T.exp: _mean_value(torch.exp, B._increasing(torch.exp)),
    TF.sinh: _mean_value(torch.sinh, _d_sinh), T.sinh: _mean_value(torch.sinh, _d_sinh),
}  # fmt: skip
B.AFFINE_RULES.update({f: _guard(rule) for f, rule in _RULES.items()})
