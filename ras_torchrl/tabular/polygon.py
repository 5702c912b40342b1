"""Exact discrete-time sets of the double integrator by convex polygon recursion (test oracle).

The dynamics are linear, ``x' = A x + B (u + d)`` with ``A = [[1, dt], [0, 1]]`` and
``B = [dt**2, dt]``, so the one-step robust predecessor of a convex polygon ``S`` is convex:

    Pre(S) = {x : exists u in U, for all d in D, f(x, u, d) in S} = A^-1 ((S ⊖ B D) ⊕ (-B U)),

(``⊖``: Pontryagin difference, exact on the half-plane form; ``⊕``: Minkowski sum with a segment,
exact on the vertex form). The controls and disturbances are continuous intervals here, unlike
the grid solver's finite sets.

- Kernel (eq. AS_Set_Definition): ``K_0 = T ∩ C`` (the target strip inside the domain, convex),
  ``K_{k+1} = K_0 ∩ Pre(K_k)``, a decreasing sequence of convex polygons.
- RAS set (eq. RAS_Set_Definition): a state beyond the obstacle can never cross it (one step
  moves ``x1`` by at most ``dt*domain + dt**2*(u_max + d_max)``, less than the obstacle's width),
  so RAS lies in the convex component ``C'`` of C on the target's side. Since ``AS ⊆ Pre(AS)``
  and ``AS ⊆ C'``, ``R_{k+1} = AS ∪ (C' ∩ Pre(R_k)) = C' ∩ Pre(R_k)`` stays convex;
  ``reach_avoid_stay_set`` checks these facts numerically instead of assuming them.

Polygons are ``(n, 2)`` float64 arrays of vertices in counter-clockwise order (empty: ``(0, 2)``).
The sets are open; the polygons are their closures (same area).
"""

from __future__ import annotations

import dataclasses

import numpy as np

EMPTY = np.zeros((0, 2))


def area(poly: np.ndarray) -> float:
    """Shoelace area of a CCW polygon."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def box(x_low: float, x_high: float, y_low: float, y_high: float) -> np.ndarray:
    return np.array([[x_low, y_low], [x_high, y_low], [x_high, y_high], [x_low, y_high]], dtype=float)


def halfplanes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edges of a CCW polygon as ``a_i . x <= b_i`` with unit normals ``a_i``."""
    edge = np.roll(poly, -1, axis=0) - poly
    a = np.stack((edge[:, 1], -edge[:, 0]), axis=1)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.einsum("ij,ij->i", a, poly)


def _line_intersection(a1, b1, a2, b2):
    """The crossing of two boundary lines (inf/nan for parallel ones, caught by the final validation)."""
    det = a1[0] * a2[1] - a1[1] * a2[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.array([(b1 * a2[1] - b2 * a1[1]) / det, (a1[0] * b2 - a2[0] * b1) / det])


def from_halfplanes(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """The bounded convex polygon ``{x : a x <= b}`` (the sorted-angle deque algorithm).

    The half-planes must bound the set (every use here includes a box's edges).
    """
    angle = np.arctan2(a[:, 1], a[:, 0])
    angle[angle > np.pi - 1e-12] -= 2 * np.pi  # -pi and pi are one direction
    keep: list[int] = []
    for i in np.argsort(angle, kind="stable"):  # of (nearly) parallel half-planes keep the tightest
        if keep and angle[i] - angle[keep[-1]] < 1e-7:
            if b[i] < b[keep[-1]]:
                keep[-1] = i
        else:
            keep.append(i)
    dq: list[int] = []

    def outside(point, i):
        return float(a[i] @ point) > b[i] + tol

    for i in keep:
        while len(dq) >= 2 and outside(_line_intersection(a[dq[-2]], b[dq[-2]], a[dq[-1]], b[dq[-1]]), i):
            dq.pop()
        while len(dq) >= 2 and outside(_line_intersection(a[dq[0]], b[dq[0]], a[dq[1]], b[dq[1]]), i):
            dq.pop(0)
        dq.append(i)
    while len(dq) >= 3 and outside(_line_intersection(a[dq[-2]], b[dq[-2]], a[dq[-1]], b[dq[-1]]), dq[0]):
        dq.pop()
    while len(dq) >= 3 and outside(_line_intersection(a[dq[0]], b[dq[0]], a[dq[1]], b[dq[1]]), dq[-1]):
        dq.pop(0)
    if len(dq) < 3:
        return EMPTY
    vertices = []
    for j in range(len(dq)):
        p, q = dq[j], dq[(j + 1) % len(dq)]
        det = a[p][0] * a[q][1] - a[p][1] * a[q][0]
        if det <= 0:  # consecutive normals turning by >= pi: the set is empty or degenerate
            return EMPTY
        vertices.append(_line_intersection(a[p], b[p], a[q], b[q]))
    poly = _clean(np.array(vertices))
    if len(poly) < 3 or area(poly) <= 0 or np.any(poly @ a.T > b + 1e-6):
        return EMPTY
    return poly


def _clean(poly: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Drop repeated vertices, then vertices on a straight line between their neighbours."""
    if len(poly) == 0:
        return poly
    poly = poly[np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1) > tol]
    changed = True
    while changed and len(poly) >= 3:
        e1, e2 = poly - np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0) - poly
        cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        keep = cross > tol * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        changed = not keep.all()
        poly = poly[keep]
    return poly


def intersect(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``P ∩ Q`` of two convex polygons."""
    if len(p) < 3 or len(q) < 3:
        return EMPTY
    (ap, bp), (aq, bq) = halfplanes(p), halfplanes(q)
    return from_halfplanes(np.concatenate((ap, aq)), np.concatenate((bp, bq)))


def erode_segment(poly: np.ndarray, s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """Pontryagin difference ``P ⊖ [s1, s2] = {x : x + s in P for all s on the segment}``."""
    if len(poly) < 3:
        return EMPTY
    a, b = halfplanes(poly)
    support = np.maximum(a @ s1, a @ s2)
    return from_halfplanes(a, b - support)


def minkowski_segment(poly: np.ndarray, s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """Minkowski sum ``P ⊕ [s1, s2]``, by merging the edge sequences sorted by angle."""
    if len(poly) < 3:
        return EMPTY
    edges = np.concatenate((np.roll(poly, -1, axis=0) - poly, [s2 - s1, s1 - s2]))
    edges = edges[np.linalg.norm(edges, axis=1) > 0]
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), 2 * np.pi)
    edges = edges[np.argsort(angles, kind="stable")]

    def lowest(points):
        return points[np.lexsort((points[:, 0], points[:, 1]))[0]]

    start = lowest(poly) + lowest(np.stack((s1, s2)))
    vertices = start + np.concatenate(([[0.0, 0.0]], np.cumsum(edges, axis=0)[:-1]))
    return _clean(vertices)


@dataclasses.dataclass(frozen=True)
class LinearGame:
    """``x' = A x + B (u + d)`` with ``u in [u_low, u_high]``, ``d in [d_low, d_high]`` (scalars)."""

    A: np.ndarray
    B: np.ndarray
    u_low: float
    u_high: float
    d_low: float
    d_high: float

    def pre(self, target: np.ndarray) -> np.ndarray:
        """``Pre(S) = A^-1 ((S ⊖ B D) ⊕ (-B U))``: the states that can be forced into ``S`` in one step."""
        robust = erode_segment(target, self.B * self.d_low, self.B * self.d_high)
        shifted = minkowski_segment(robust, -self.B * self.u_high, -self.B * self.u_low)
        if len(shifted) < 3:
            return EMPTY
        mapped = shifted @ np.linalg.inv(self.A).T
        return mapped if np.linalg.det(self.A) > 0 else mapped[::-1]


def double_integrator_game(problem) -> LinearGame:
    """The double integrator of PROBLEMS.md as a ``LinearGame``."""
    dt = problem.dt
    return LinearGame(
        np.array([[1.0, dt], [0.0, 1.0]]),
        np.array([dt**2, dt]),
        -problem.u_max,
        problem.u_max,
        -problem.d_max,
        problem.d_max,
    )


@dataclasses.dataclass(frozen=True)
class Recursion:
    polygon: np.ndarray
    iterations: int
    converged: bool
    areas: list[float]
    checks: dict[str, float]  # numerical verifications (0 means the fact holds exactly)

    @property
    def area(self) -> float:
        return area(self.polygon)


def _iterate(step, start: np.ndarray, tolerance: float, max_iterations: int):
    """Apply ``step`` until the area changes by at most ``tolerance``; returns all iterates."""
    polys = [start]
    for _ in range(max_iterations):
        polys.append(step(polys[-1]))
        if abs(area(polys[-1]) - area(polys[-2])) <= tolerance or len(polys[-1]) < 3:
            return polys, True
    return polys, False


def _not_nested(inner: list[np.ndarray], outer: list[np.ndarray]) -> float:
    """``max_k area(inner_k \\ outer_k)``: 0 when every ``inner_k ⊆ outer_k``."""
    return max(area(p) - area(intersect(p, q)) for p, q in zip(inner, outer, strict=True))


def viability_kernel(problem, tolerance: float = 1e-10, max_iterations: int = 20000) -> Recursion:
    """AS for the double integrator: ``K_{k+1} = K_0 ∩ Pre(K_k)``, ``K_0 = T ∩ C``, until the area
    changes by at most ``tolerance``."""
    c, r, dom = problem.target_center, problem.target_radius, problem.domain
    if abs(problem.obstacle_center - c) < problem.obstacle_radius + r:
        raise ValueError("the polygon oracle needs the obstacle apart from the target (T ∩ C convex)")
    k0 = box(max(c - r, -dom), min(c + r, dom), -dom, dom)
    return robust_kernel(double_integrator_game(problem), k0, tolerance, max_iterations)


def robust_kernel(
    game: LinearGame, k0: np.ndarray, tolerance: float = 1e-10, max_iterations: int = 20000
) -> Recursion:
    """The robust control-invariant kernel of a convex polygon ``K_0`` under ``game``:
    ``K_{k+1} = K_0 ∩ Pre(K_k)`` until the area changes by at most ``tolerance``.

    Every iterate contains the kernel; a final iterate with ``checks["not_invariant"] == 0``
    (``K ⊆ Pre(K)``) is also inside it, so it is the kernel exactly.
    """
    polys, converged = _iterate(lambda s: intersect(k0, game.pre(s)), k0, tolerance, max_iterations)
    kernel = polys[-1]
    checks = {
        "not_decreasing": _not_nested(polys[1:], polys[:-1]),
        "not_invariant": area(kernel) - area(intersect(kernel, game.pre(kernel))),
    }
    return Recursion(kernel, len(polys) - 1, converged, [area(p) for p in polys], checks)


def reach_avoid_stay_set(
    problem, kernel: np.ndarray, tolerance: float = 1e-10, max_iterations: int = 20000
) -> Recursion:
    """RAS for the double integrator: ``R_0 = AS``, ``R_{k+1} = C' ∩ Pre(R_k)`` (module docstring)."""
    game = double_integrator_game(problem)
    dom = problem.domain
    obstacle_low = problem.obstacle_center - problem.obstacle_radius
    obstacle_high = problem.obstacle_center + problem.obstacle_radius
    if problem.obstacle_center < problem.target_center:
        raise ValueError("the polygon oracle assumes the obstacle on the +x1 side of the target")
    jump = problem.dt * dom + problem.dt**2 * (problem.u_max + problem.d_max)
    c_prime = box(-dom, obstacle_low, -dom, dom)
    polys, converged = _iterate(lambda s: intersect(c_prime, game.pre(s)), kernel, tolerance, max_iterations)
    ras = polys[-1]
    beyond = box(obstacle_high, dom, -dom, dom)
    checks = {
        # the obstacle cannot be jumped over in one step (> 0 means the reasoning fails) ...
        "jump_over_obstacle": max(0.0, jump - 2 * problem.obstacle_radius),
        # ... and indeed no state beyond it can be forced into the final set
        "reachable_beyond_obstacle": area(intersect(beyond, game.pre(ras))),
        # AS ⊆ C' and AS ⊆ Pre(AS), hence AS ∪ (C' ∩ Pre(R)) = C' ∩ Pre(R)
        "kernel_outside_c_prime": area(kernel) - area(intersect(kernel, c_prime)),
        "kernel_not_invariant": area(kernel) - area(intersect(kernel, game.pre(kernel))),
        # the sequence grows: every R_k ⊆ R_{k+1}
        "not_increasing": _not_nested(polys[:-1], polys[1:]),
    }
    return Recursion(ras, len(polys) - 1, converged, [area(p) for p in polys], checks)


def contains(poly: np.ndarray, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether ``points`` (``(..., 2)``) lie inside the polygon by more than ``margin``."""
    if len(poly) < 3:
        return np.zeros(points.shape[:-1], dtype=bool)
    a, b = halfplanes(poly)
    return np.all(points @ a.T < b - margin, axis=-1)
