"""The `Problem` base class: one definition of a RAS problem that every backend uses.

A problem is the discrete-time game ``x' = f(x, u, d)`` (explicit Euler, then
saturations) with a target margin ``g`` (``g > 0 <=> x in T``) and a safety margin
``l`` (``l > 0 <=> x in C``, domain box included), paper eqs. (1)-(3) and
``shared/spec/PROBLEMS.md``. All functions are batched torch functions: any leading
batch shape, float32 or float64, any device.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import torch

TWO_PI = 2.0 * math.pi


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to ``[-pi, pi)``."""
    return torch.remainder(a + math.pi, TWO_PI) - math.pi


@dataclasses.dataclass(frozen=True)
class Problem:
    """Base class of the RAS problems; subclasses are frozen dataclasses of constants.

    Subclasses set the class variables and implement ``_step``, ``target_margin``,
    ``safety_margin`` and the ``*_bounds`` properties (pairs of tuples ``(low, high)``).
    """

    name: ClassVar[str]
    state_names: ClassVar[tuple[str, ...]]
    control_names: ClassVar[tuple[str, ...]]
    disturbance_names: ClassVar[tuple[str, ...]]
    #: state dimensions that are angles, wrapped to [-pi, pi) (periodic on a grid)
    angle_dims: ClassVar[tuple[int, ...]] = ()

    dt: float = 0.1

    # ----------------------------------------------------------------- sizes
    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def control_dim(self) -> int:
        return len(self.control_names)

    @property
    def disturbance_dim(self) -> int:
        return len(self.disturbance_names)

    # ----------------------------------------------------------------- boxes
    @property
    def control_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        raise NotImplementedError

    @property
    def disturbance_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        raise NotImplementedError

    @property
    def sample_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        raise NotImplementedError

    def _const(self, name: str, values, dtype=torch.float32, device="cpu") -> torch.Tensor:
        """A constant as a tensor, cached per name, dtype and device."""
        cache = self.__dict__.setdefault("_tensor_cache", {})
        key = (name, dtype, torch.device(device))
        if key not in cache:
            cache[key] = torch.tensor(values, dtype=dtype, device=device)
        return cache[key]

    def _box(self, which: str, dtype=torch.float32, device="cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """(low, high) of the ``control``, ``disturbance`` or ``sample`` box as tensors."""
        low, high = getattr(self, f"{which}_bounds")
        return (
            self._const(f"{which}_low", low, dtype, device),
            self._const(f"{which}_high", high, dtype, device),
        )

    @property
    def control_low(self) -> torch.Tensor:
        return self._box("control")[0]

    @property
    def control_high(self) -> torch.Tensor:
        return self._box("control")[1]

    @property
    def disturbance_low(self) -> torch.Tensor:
        return self._box("disturbance")[0]

    @property
    def disturbance_high(self) -> torch.Tensor:
        return self._box("disturbance")[1]

    @property
    def sample_low(self) -> torch.Tensor:
        return self._box("sample")[0]

    @property
    def sample_high(self) -> torch.Tensor:
        return self._box("sample")[1]

    # ----------------------------------------------------------------- input checks
    def _check_last_dim(self, t: torch.Tensor, size: int, what: str) -> None:
        if not isinstance(t, torch.Tensor):
            raise TypeError(f"{self.name}: {what} must be a torch.Tensor, got {type(t).__name__}")
        if t.ndim == 0 or t.shape[-1] != size:
            raise ValueError(f"{self.name}: {what} must have shape (..., {size}), got {tuple(t.shape)}")

    def check_finite(self, t: torch.Tensor, what: str) -> None:
        """Raise ``ValueError`` naming ``what`` and the offending entries if ``t`` is not finite."""
        if bool(torch.isfinite(t.sum())):  # fast path: one reduction; an overflowing sum falls through
            return
        bad = ~torch.isfinite(t)
        if bad.any():
            idx = bad.nonzero().tolist()
            shown = ", ".join(str(tuple(i)) for i in idx[:5]) + (" ..." if len(idx) > 5 else "")
            raise ValueError(f"{self.name}: non-finite {what} ({int(bad.sum())} entries, at {shown})")

    # ----------------------------------------------------------------- game
    def clip_control(self, u: torch.Tensor) -> torch.Tensor:
        low, high = self._box("control", u.dtype, u.device)
        return torch.clamp(u, low, high)

    def clip_disturbance(self, d: torch.Tensor) -> torch.Tensor:
        low, high = self._box("disturbance", d.dtype, d.device)
        return torch.clamp(d, low, high)

    def step(self, x: torch.Tensor, u: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """``x' = f(x, u, d)``; controls and disturbances outside their box are clipped to it.

        ``x``, ``u`` and ``d`` broadcast over their leading dimensions.
        """
        self._check_last_dim(x, self.state_dim, "state")
        self._check_last_dim(u, self.control_dim, "control action")
        self._check_last_dim(d, self.disturbance_dim, "disturbance action")
        batch = torch.broadcast_shapes(x.shape[:-1], u.shape[:-1], d.shape[:-1])
        x = x.expand(*batch, self.state_dim)
        u = self.clip_control(u.to(x.dtype)).expand(*batch, self.control_dim)
        d = self.clip_disturbance(d.to(x.dtype)).expand(*batch, self.disturbance_dim)
        return self._step(self._coords(x), u.movedim(-1, 0), d.movedim(-1, 0))

    def _step(self, x: torch.Tensor, u: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """``f`` on coordinate-first tensors ``x [n, *B]``, ``u [m_u, *B]``, ``d [m_d, *B]``
        (clipped, same batch shape); returns ``[*B, n]`` (use ``_stack``)."""
        raise NotImplementedError

    def target_margin(self, x: torch.Tensor) -> torch.Tensor:
        """``g(x)``, positive exactly inside the target set T (paper eq. 2)."""
        raise NotImplementedError

    def safety_margin(self, x: torch.Tensor) -> torch.Tensor:
        """``l(x)``, positive exactly inside the constraint set C, domain box included (eq. 3)."""
        raise NotImplementedError

    def gbar(self, x: torch.Tensor) -> torch.Tensor:
        """``gbar(x) = min(g(x), l(x))``, the stage-H reward (paper Sec. IV-A)."""
        return torch.minimum(self.target_margin(x), self.safety_margin(x))

    def sample(
        self,
        n: int,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> torch.Tensor:
        """``n`` states drawn uniformly from the sampling box, shape ``(n, state_dim)``."""
        if int(n) != n or n < 0:
            raise ValueError(f"{self.name}: sample size must be a non-negative integer, got {n!r}")
        if device is None:
            device = generator.device if generator is not None else "cpu"
        low, high = self._box("sample", dtype, device)
        r = torch.rand(self.state_dim, int(n), generator=generator, dtype=dtype, device=device)
        return low + r.T * (high - low)  # coordinate-major storage, see ``_stack``

    def _coords(self, x: torch.Tensor) -> torch.Tensor:
        """State coordinates first: ``[n, *batch]`` (a view; contiguous rows for ``_stack`` output)."""
        self._check_last_dim(x, self.state_dim, "state")
        return x.movedim(-1, 0)

    @staticmethod
    def _stack(coords) -> torch.Tensor:
        """Inverse of ``_coords``: ``[*batch, n]`` stored coordinate-major.

        Stacking along a new last dimension writes strided memory and costs several times
        more than the dynamics on CPU; the coordinate-major view keeps every coordinate
        contiguous for the next step.
        """
        return torch.stack(tuple(coords), dim=0).movedim(0, -1)

    def describe(self) -> dict:
        """The problem's constants, as plain data (for checkpoints and run directories)."""
        return {"name": self.name, **dataclasses.asdict(self)}
