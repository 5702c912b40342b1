"""Sound certificates of whole trajectories from small boxes of starts (``certify.method=tubes``).

For problems whose state is too large for a grid of cells (the VTOL's 18 dimensions), a start box
``B_0`` is bounded through the closed loop step after step: ``B_{t+1}`` holds
``f(x, pi_RAS(x), d)`` for every ``x`` of ``B_t`` and every ``d`` of the disturbance box, and so
every state that a trajectory from ``B_0`` can reach at step ``t``, whatever the disturbance
sequence. Each ``B_t`` is a zonotope ``c + G e`` (an affine form of :mod:`.affine`) over the start
box's generators and one per step and disturbance entry, so the correlations along the
trajectory survive: what interval arithmetic adds up every step (the wrapping effect), the form
keeps. After every step the form's interval radius becomes generators of its own, and past
``max_generators`` the least of them are boxed into one per dimension (Girard's reduction), which
only enlarges the set.

What a start box gets, with ``g`` and ``l`` bounded over each ``B_t``:

- **entry**: the first step ``t`` with ``g > 0`` on ``B_t`` and ``l > 0`` on ``B_0..B_t``: every
  trajectory from the box reaches ``T`` without leaving ``C`` within ``t`` steps (reach-avoid);
- **horizon**: ``l > 0`` on every ``B_t`` up to the horizon ``T`` and ``g > 0`` from some step
  on: the RAS task of the evaluation protocol (PROBLEMS.md) over ``T`` steps, for every
  disturbance sequence;
- **forever**: horizon, and ``B_T`` lies in a *recurrent* set ``W``: a parallelotope
  ``c + B diag(s) e`` whose own tube stays in ``T ∩ C`` and lies inside ``W``
  again at some step ``s >= 1``. Every trajectory from ``W`` is then in ``T ∩ C`` forever (by
  induction on its returns to ``W``), so every trajectory from the start box does the RAS task
  with no horizon.

A single zonotope cannot follow a feedback that switches inside it: where ``pi_RAS`` saturates at
one end of its box on part of ``B_t`` and at the other on the rest, the bound of the action is the
whole box, and the tube widens by the control's whole reach every step (docs/certification.md
measures it).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import torch

from envs import Problem

from ..progress import bar as progress_bar
from .bounds import Box, UnboundedOperation
from .certify import CERTIFIED, FALSIFIED, UNDECIDED, SoundnessError, _widened

log = logging.getLogger(__name__)

_EPS = torch.finfo(torch.float64).eps

#: the edges tried for the recurrent set, in order (:meth:`Parallelotope.around`)
BASES = ("largest", "principal", "axes")

#: a zonotope ``c + G e``: centres ``[N, n]`` and generators ``[N, n, k]``
Zonotope = tuple[torch.Tensor, torch.Tensor]


def box_zonotope(lower: torch.Tensor, upper: torch.Tensor) -> Zonotope:
    """The boxes ``[lower, upper]`` (``[N, n]``) as zonotopes, one generator per dimension."""
    lower, upper = lower.double(), upper.double()
    slack = 2 * _EPS * (lower.abs() + upper.abs())  # the rounding of the centre and half-width
    return (lower + upper) / 2, torch.diag_embed((upper - lower) / 2 + slack)


@dataclasses.dataclass
class Tube:
    """``N`` tubes over ``steps`` steps: ``lower``, ``upper`` ``[steps + 1, N, n]`` hold every
    reachable state at each step; ``safe`` / ``in_target`` ``[steps + 1, N]``: ``l > 0`` / ``g > 0``
    on the whole set of that step; ``inside`` ``[steps + 1, N]``: the set lies in the recurrent set
    the tube was asked about (all ``False`` without one); ``final``: the last step's zonotope."""

    lower: torch.Tensor
    upper: torch.Tensor
    safe: torch.Tensor
    in_target: torch.Tensor
    inside: torch.Tensor
    final: Zonotope

    @property
    def entry_step(self) -> torch.Tensor:
        """Per tube: the first step in ``T``, safe until then (``steps + 1``: none)."""
        steps = len(self.in_target)
        first = torch.where(self.in_target & self.safe.cumprod(0).bool(), torch.arange(steps)[:, None], steps)
        return first.amin(0)

    def horizon_certified(self) -> torch.Tensor:
        """Per tube: safe at every step, and in ``T`` from some step to the horizon (at the last
        step at least, as the evaluation's rollouts count it)."""
        return self.safe.all(0) & self.in_target[-1]


@dataclasses.dataclass
class Parallelotope:
    """``{c + P e : |e| <= 1}`` with ``P [n, n]`` invertible; ``Q`` a computed inverse and ``rho``
    a bound of ``|I - Q P|_inf`` (rounding included), so ``|P^-1 z|_inf <= |Q z|_inf / (1 - rho)``."""

    c: torch.Tensor
    P: torch.Tensor
    Q: torch.Tensor
    rho: float

    def zonotope(self) -> Zonotope:
        return self.c[None], self.P[None]

    def holds(self, c: torch.Tensor, G: torch.Tensor) -> torch.Tensor:
        """Whether each zonotope ``c [N, n] + G [N, n, k] e`` lies inside: ``|P^-1 (x - c_W)|_inf <= 1``
        for each of its points ``x``, bounded through ``Q`` and ``rho``, the products' rounding added."""
        offset = c - self.c
        centre = (offset @ self.Q.T).abs()
        reach = torch.einsum("ij,njk->nik", self.Q, G).abs().sum(-1)
        terms = G.shape[-1] + 2 * c.shape[-1] + 2
        rounding = (
            terms
            * _EPS
            * (offset.abs() @ self.Q.abs().T + torch.einsum("ij,njk->nik", self.Q.abs(), G.abs()).sum(-1))
        )
        return ((centre + reach + rounding) * (1 + 4 * _EPS) <= 1 - self.rho).all(-1)

    @classmethod
    def around(cls, forms: Zonotope, inflate: float, basis: str) -> Parallelotope | None:
        """The least parallelotope with edges along ``basis`` that holds every zonotope of
        ``forms``, widened by ``inflate`` of its half-widths; ``basis``: ``"axes"``, ``"principal"``
        (the first form's left singular vectors) or ``"largest"`` (its ``n`` longest generators);
        ``None`` where those are too few or nearly singular."""
        c, G = forms
        n = c.shape[-1]
        if basis == "axes":
            B = torch.eye(n, dtype=torch.float64)
        elif basis == "principal":
            B = torch.linalg.svd(G[0], full_matrices=True)[0]
        else:
            if G.shape[-1] < n:
                return None
            longest = G[0].norm(dim=0).argsort(descending=True)[:n]
            B = G[0][:, longest] / G[0][:, longest].norm(dim=0).clamp(min=1e-300)
        if not torch.isfinite(B).all() or torch.linalg.cond(B) > 1e6:
            return None
        B_inv = torch.linalg.inv(B)
        centre = c.mean(0)
        reach = ((c - centre) @ B_inv.T).abs() + torch.einsum("ij,njk->nik", B_inv, G).abs().sum(-1)
        P = B * (reach.amax(0) * (1 + inflate) + 1e-12)
        Q = torch.linalg.inv(P)
        residual = torch.eye(n, dtype=torch.float64) - Q @ P
        rho = float(residual.abs().sum(-1).max() + 2 * n * _EPS * (Q.abs() @ P.abs()).sum(-1).max())
        return cls(centre, P, Q, rho) if rho < 0.5 else None


def _reduce(G: torch.Tensor, r: torch.Tensor, max_generators: int) -> torch.Tensor:
    """The generators ``[N, n, k']`` (``k' <= max_generators``) of a zonotope holding
    ``c + G e ± r``: the radius becomes one generator per dimension, and past the cap the
    generators with the least ``|g|_1 - |g|_inf`` are boxed into one per dimension (Girard 2005)."""
    n = G.shape[-2]
    G = torch.cat((G, torch.diag_embed(r)), dim=-1)
    G = G[..., G.abs().sum((0, 1)) != 0]  # generators that are zero in every tube
    if G.shape[-1] <= max_generators:
        return G
    keep = max_generators - n
    score = G.abs().sum(-2) - G.abs().amax(-2)  # [N, k]
    order = score.argsort(dim=-1, descending=True)
    kept = torch.gather(G, -1, order[:, None, :keep].expand(-1, n, -1))
    rest = torch.gather(G, -1, order[:, None, keep:].expand(-1, n, -1)).abs().sum(-1)
    rest = rest * (1 + 2 * G.shape[-1] * _EPS)  # the sum's rounding, outward
    return torch.cat((kept, torch.diag_embed(rest)), dim=-1)


def tube(
    problem: Problem,
    policy: Callable,
    start: Zonotope,
    steps: int,
    max_generators: int = 64,
    action_margin: float = 1e-5,
    recurrent: Parallelotope | None = None,
    progress=False,
    deadline: float | None = None,
) -> Tube:
    """The :class:`Tube` of the zonotopes ``start`` under ``policy`` (a torch function of the state,
    evaluated on Boxes) and every disturbance sequence, over ``steps`` steps. Past ``deadline``
    (``time.monotonic()``), or once every tube has left ``C`` (none can be certified then), the
    steps left are unbounded: neither safe nor in ``T``."""
    if max_generators <= problem.state_dim:
        raise ValueError(
            f"certify.tubes.max_generators ({max_generators}) must exceed the state dimension "
            f"{problem.state_dim}"
        )
    c, G = start
    N, n = c.shape
    d_low, d_high = problem.disturbance_low.double(), problem.disturbance_high.double()
    d_mid, d_half = (d_low + d_high) / 2, (d_high - d_low) / 2
    m = d_mid.numel()
    half_u = (problem.control_high - problem.control_low).double() / 2
    lo = hi = None
    alive = torch.ones(N, dtype=torch.bool)  # safe at every step so far
    rows = {"lower": [], "upper": [], "safe": [], "in_target": [], "inside": []}
    bar = progress_bar(progress, total=steps, desc="certify: tube steps", leave=False)
    with torch.no_grad():
        for t in range(steps + 1):
            k = G.shape[-1]
            zero = torch.zeros(N, n, m, dtype=torch.float64)
            x = Box.affine(c, torch.cat((G, zero), -1), torch.zeros_like(c), lo, hi)
            try:
                g, l = problem.target_margin(x), problem.safety_margin(x)
            except UnboundedOperation as exc:
                raise UnboundedOperation(f"{type(problem).__name__} cannot be certified: {exc}") from None
            rows["lower"].append(x.lo), rows["upper"].append(x.hi)
            finite = torch.isfinite(c).all(-1) & torch.isfinite(G).all(-1).all(-1)  # else no proof
            rows["safe"].append((l.lo > 0) & finite), rows["in_target"].append((g.lo > 0) & finite)
            rows["inside"].append(
                torch.zeros(N, dtype=torch.bool) if recurrent is None else recurrent.holds(c, G)
            )
            alive &= rows["safe"][-1]
            if t == steps or not alive.any():  # at the horizon, or no tube can be certified any more
                break
            if deadline is not None and time.monotonic() > deadline:
                log.warning("certify: out of time after %d of %d tube steps", t, steps)
                break
            G_d = torch.cat(
                (torch.zeros(N, m, k, dtype=torch.float64), torch.diag_embed(d_half.expand(N, m))), -1
            )
            d = Box.affine(d_mid.expand(N, m), G_d, torch.zeros(N, m, dtype=torch.float64), d_low, d_high)
            try:
                nxt = problem.step(x, _widened(policy(x), half_u * action_margin, x), d)
            except UnboundedOperation as exc:
                raise UnboundedOperation(f"{type(problem).__name__} cannot be certified: {exc}") from None
            if nxt.aff is None:  # no form survived: the interval, as generators of its own
                c, G, r = (
                    (nxt.lo + nxt.hi) / 2,
                    torch.zeros(N, n, 0, dtype=torch.float64),
                    (nxt.hi - nxt.lo) / 2,
                )
            else:
                c, G, r = nxt.aff
            G, lo, hi = _reduce(G, r, max_generators), nxt.lo, nxt.hi
            bar.update(1)
    bar.close()
    for name, values in rows.items():  # out of time: the steps not bounded are unknown
        fill = (
            torch.full((N, n), float("nan"))
            if name in ("lower", "upper")
            else torch.zeros(N, dtype=torch.bool)
        )
        values += [fill.to(values[0].dtype)] * (steps + 1 - len(values))
    return Tube(**{name: torch.stack(values) for name, values in rows.items()}, final=(c, G))


def return_step(problem: Problem, policy: Callable, w: Parallelotope, steps: int, **kw) -> int:
    """The first step ``s >= 1`` at which the tube from ``w`` lies inside ``w`` again, in ``T ∩ C``
    at every step up to it; 0 if there is none within ``steps``."""
    t = tube(problem, policy, w.zonotope(), steps, recurrent=w, **kw)
    ok = (t.safe & t.in_target).cumprod(0).bool()[:, 0]
    hits = (ok & t.inside[:, 0]).nonzero().squeeze(1)
    hits = hits[hits >= 1]
    return int(hits[0]) if len(hits) else 0


@dataclasses.dataclass
class TubeCertificate:
    """What the tubes from the start boxes ``[lower, upper]`` certify, per box (module docstring):
    ``entry`` (``> steps``: none), ``horizon``, ``forever``; the recurrent set and its return step
    (``None`` and 0 if none was found); the median width of the tubes' boxes per step
    ``[steps + 1, n]`` (over the tubes whose bounds are finite)."""

    lower: torch.Tensor
    upper: torch.Tensor
    steps: int
    entry: torch.Tensor
    horizon: torch.Tensor
    forever: torch.Tensor
    recurrent: Parallelotope | None
    return_step: int
    width: torch.Tensor
    seconds: float


def certify_tubes(
    problem: Problem,
    policy: Callable,
    lower: torch.Tensor,
    upper: torch.Tensor,
    steps: int,
    max_generators: int = 64,
    action_margin: float = 1e-5,
    inflate: tuple[float, ...] = (0.5, 0.2, 0.1, 0.05, 0.02),
    progress=False,
    minutes: float | None = None,
) -> TubeCertificate:
    """The :class:`TubeCertificate` of the start boxes under ``policy`` (``pi_RAS``).

    The recurrent set is the parallelotope around the last sets of the tubes certified over the
    horizon, along the first of :data:`BASES` and widened by the first share in ``inflate`` that
    make it recurrent
    (:func:`return_step`); every tube certified over the horizon lies in it at its last step, so
    it is certified forever."""
    begin = time.perf_counter()
    deadline = None if minutes is None else time.monotonic() + 60 * minutes
    kw = {"max_generators": max_generators, "action_margin": action_margin}
    t = tube(problem, policy, box_zonotope(lower, upper), steps, progress=progress, deadline=deadline, **kw)
    horizon = t.horizon_certified()
    forever, recurrent, back = torch.zeros_like(horizon), None, 0
    if horizon.any():
        finals = (t.final[0][horizon], t.final[1][horizon])
        tries = (Parallelotope.around(finals, share, basis) for basis in BASES for share in inflate)
        for w in filter(None, tries):
            back = return_step(problem, policy, w, steps, **kw)
            if back:
                recurrent = w
                forever = horizon & w.holds(*t.final)
                break
    width = t.upper - t.lower
    finite = torch.isfinite(width).all(-1)
    median = [
        width[s][finite[s]].median(0).values
        if finite[s].any()
        else torch.full((width.shape[-1],), float("inf"))
        for s in range(steps + 1)
    ]
    return TubeCertificate(
        lower,
        upper,
        steps,
        t.entry_step,
        horizon,
        forever,
        recurrent,
        back,
        torch.stack(median),
        time.perf_counter() - begin,
    )


def summarize_tubes(
    cert: TubeCertificate, failures: torch.Tensor | None, failure_steps: int | None = None
) -> tuple[dict, torch.Tensor]:
    """``(summary, status)``: the figures of ``certificate.json`` and the start boxes' statuses of
    ``boxes.npz`` (1: certified forever; 0: not; -1: holding a start of ``failures``, the run's
    counterexamples over ``failure_steps`` steps). Raises :class:`~.certify.SoundnessError` if a
    box certified with no horizon, or over the same horizon, holds a failure."""
    status = torch.where(cert.forever, CERTIFIED, UNDECIDED).to(torch.int8)
    if failures is not None and len(failures):
        x = failures.double()[:, None]
        hit = ((x >= cert.lower) & (x <= cert.upper)).all(-1)  # [failures, boxes]
        # a start that fails within another horizon may still do the task within this one
        certified = cert.horizon if failure_steps == cert.steps else cert.forever
        bad = hit & certified
        if bad.any():
            i = int(bad.any(1).nonzero()[0])
            raise SoundnessError(
                f"{int(bad.any(1).sum())} counterexample starts lie in certified start boxes, e.g. "
                f"{failures[i].tolist()}: the bounds are unsound somewhere (please report it)"
            )
        status[hit.any(0)] = FALSIFIED
    reached = cert.entry <= cert.steps

    def share(mask):
        return float(mask.float().mean()) if len(mask) else 0.0

    summary = {
        "method": "tubes",
        "certified_fraction": share(cert.forever),
        "horizon_fraction": share(cert.horizon),
        "entry_fraction": share(reached),
        "entry_steps_median": float(cert.entry[reached].float().median()) if reached.any() else None,
        "falsified_boxes": int((status == FALSIFIED).sum()),
        "starts": len(cert.lower),
        "start_width": ((cert.upper - cert.lower) / 2).mean(0).tolist() if len(cert.lower) else None,
        "steps": cert.steps,
        "recurrent_return_step": cert.return_step,
        "seconds": cert.seconds,
    }
    return summary, status
