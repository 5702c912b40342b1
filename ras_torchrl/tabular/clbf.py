"""A quadratic control Lyapunov-barrier function (CLBF) baseline for the double integrator.

In the spirit of Meng et al. 2022: one function ``W(x) = |x|_P = sqrt(x^T P x)`` is both a
control Lyapunov function (for every state some admissible control decreases it against every
disturbance) and a barrier (its sublevel set lies in the safe set). ``P`` comes from a
discrete-time LQR design of the nominal system (d = 0). The controller is the CLF's own
pointwise min-max control ``u(x) = argmin_u max_d |f(x, u, d)|_P``, which for this quadratic
``W`` is exactly ``clip(-<A x, B>_P / |B|_P^2 - (d_low + d_high) / 2, U)`` (the max over ``d`` of
a convex quadratic in ``u + d`` is attained at the ends; the min over ``u`` of that max is where
the two ends are equal, clipped). The LQR gain's own linear feedback certifies nothing here
(unsaturated, ``|u| <= 3`` cannot reject ``|d| <= 2`` on any LQR ellipse).

What is certified for ``Omega = {|x|_P < r_out}`` and ``Omega_in = {|x|_P < r_in}``:

- (a) Omega inside the safe set, exactly: ``max_Omega x1 = r_out sqrt((P^-1)_11) <= obstacle_low``
  and ``max_Omega |x2| = r_out sqrt((P^-1)_22) <= domain``.
- (b) Omega_in inside T, exactly (``r_in = target_radius / sqrt((P^-1)_11)``), and robustly
  invariant: at every state of Omega_in, ``max_d |f(x, u(x), d)|_P < r_in`` or the decrease of
  (c) holds. So Omega_in is inside AS.
- (c) robust decrease: ``max_d |f(x, u(x), d)|_P < |x|_P`` on ``r_in <= |x|_P < r_out``; hence
  Omega is invariant and every trajectory from it enters Omega_in (the decrease is bounded
  away from 0 on the compact ring) and stays.

How: ``f`` is affine in ``d``, so the max over the disturbance interval is at its ends
(exact). Over ``x`` both conditions are checked on a square grid of spacing ``delta`` in the
whitened coordinates ``z = L^T x`` (``P = L L^T``, ``|x|_P = |z|``), with the Lipschitz margin
``(|A_z| + 1) * delta / sqrt(2)``: ``min_u max_d |f(x, u, d)|_P`` is ``|A_z|``-Lipschitz in ``z``
(each ``|A x + B (u + d)|_P`` is, and min / max keep the constant) and ``|z|`` is 1-Lipschitz;
every point of a region lies within ``delta / sqrt(2)`` of a grid point, so a grid point that
beats the margin covers its cell. ``r_out`` is the largest radius below every failing grid
point of the ring.

The LQR weights ``Q = diag(1, q2)``, ``R = r`` are chosen from a log grid to maximize the area
``pi r_out^2 / sqrt(det P)`` among the certified designs (coarse grid for the search, fine for
the certificate of the chosen one).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from .polygon import double_integrator_game


def dare(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    iterations: int = 100,
    tolerance: float = 1e-13,
) -> np.ndarray:
    """Solution ``P`` of the discrete algebraic Riccati equation (structure-preserving doubling)."""
    eye = np.eye(len(A))
    a, g, h = A.copy(), B @ np.linalg.solve(R, B.T), Q.copy()
    for _ in range(iterations):
        w = np.linalg.inv(eye + g @ h)
        a, g, h_new = a @ w @ a, g + a @ w @ g @ a.T, h + a.T @ h @ w @ a
        if np.max(np.abs(h_new - h)) <= tolerance * np.max(np.abs(h_new)):
            return h_new
        h = h_new
    raise RuntimeError("DARE doubling did not converge")


@dataclasses.dataclass(frozen=True)
class CLBF:
    """The certified set ``{x : x^T P x < r_out^2}``, its controller and certificate data."""

    A: np.ndarray
    B: np.ndarray  # (2,)
    P: np.ndarray
    u_low: float
    u_high: float
    d_mid: float  # (d_low + d_high) / 2
    q2: float
    r: float
    r_in: float
    r_out: float
    delta: float  # certificate grid spacing (whitened coordinates)
    margin: float  # Lipschitz margin the grid values had to beat

    @property
    def volume(self) -> float:
        return math.pi * self.r_out**2 / math.sqrt(np.linalg.det(self.P))

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Membership of states ``(..., 2)`` in the certified set."""
        return np.einsum("...i,ij,...j->...", x, self.P, x) < self.r_out**2

    def control(self, x: np.ndarray) -> np.ndarray:
        """The CLF's min-max control ``argmin_u max_d |f(x, u, d)|_P``, shape ``(..., 1)``."""
        pb = self.P @ self.B
        u = -(x @ self.A.T @ pb) / (self.B @ pb) - self.d_mid
        return np.clip(u, self.u_low, self.u_high)[..., None]


def certify(problem, q2: float, r: float, delta: float) -> CLBF | None:
    """The CLBF of the LQR design ``Q = diag(1, q2)``, ``R = r`` (module docstring), or ``None``."""
    if problem.target_center != 0:
        raise ValueError("the CLBF baseline needs the target centred at the origin")
    game = double_integrator_game(problem)
    A, B = game.A, game.B
    P = dare(A, B[:, None], np.diag([1.0, q2]), np.array([[r]]))
    L = np.linalg.cholesky(P)
    to_x = np.linalg.inv(L.T)  # x = to_x @ z
    P_inv = np.linalg.inv(P)
    x1_reach, x2_reach = math.sqrt(P_inv[0, 0]), math.sqrt(P_inv[1, 1])
    r_safe = min((problem.obstacle_center - problem.obstacle_radius) / x1_reach, problem.domain / x2_reach)
    r_in = problem.target_radius / x1_reach
    margin = (np.linalg.norm(L.T @ A @ to_x, 2) + 1) * delta / math.sqrt(2)
    clbf = CLBF(
        A, B, P, game.u_low, game.u_high, (game.d_low + game.d_high) / 2, q2, r, r_in, r_safe, delta, margin
    )
    axis = np.arange(-r_safe - delta, r_safe + 2 * delta, delta)
    z = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    radius = np.linalg.norm(z, axis=1)
    z, radius = z[radius <= r_safe + delta], radius[radius <= r_safe + delta]
    x = z @ to_x.T
    u = clbf.control(x)[:, 0]
    nxt = np.maximum(
        *[np.linalg.norm((x @ A.T + np.outer(u + d, B)) @ L, axis=1) for d in (game.d_low, game.d_high)]
    )
    decrease = nxt - radius < -margin
    stays_inside = nxt < r_in - margin
    if np.any(~(decrease | stays_inside)[radius <= r_in + delta]):
        return None
    fails = (radius >= r_in - delta) & ~decrease
    r_out = min(r_safe, float(radius[fails].min()) - delta) if fails.any() else r_safe
    return dataclasses.replace(clbf, r_out=r_out) if r_out > r_in else None


#: LQR weights (for both ``q2`` and ``r``) searched by ``clbf_baseline``
LQR_WEIGHTS = (0.1, 0.316, 1.0, 3.16, 10.0)


def clbf_baseline(
    problem, weights=LQR_WEIGHTS, search_delta: float = 0.03, certify_delta: float = 0.01
) -> CLBF:
    """The certified CLBF of largest area over the LQR weights ``q2, r`` in ``weights``."""
    found = [
        c
        for q2, r in itertools.product(weights, weights)
        if (c := certify(problem, q2, r, search_delta)) is not None
    ]
    for candidate in sorted(found, key=lambda c: -c.volume):
        final = certify(problem, candidate.q2, candidate.r, certify_delta)
        if final is not None:
            return final
    raise ValueError(f"{problem.name}: no LQR design in the weight grid is certified")
