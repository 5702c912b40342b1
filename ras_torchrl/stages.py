"""The three learned values of the method, one record each (paper Sec. IV, PROBLEMS.md).

Stages H, V and RA share every part of the learner; they differ only in the fields below: what a
stage needs, how its seed is offset, its target rule (``avoid`` and ``reach`` of
:mod:`ras_torchrl.targets`), and the names its set and metrics take. Torch-free: the pipeline,
the evaluation, the report and the grid solver read the same record.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stage:
    """One stage: ``W(x) = min(avoid(x), max(reach(x), disc(max_u min_d W(f(x, u, d)))))``."""

    name: str  #: ``H``, ``V``, ``RA``: checkpoints ``<name>_best.pt``, metrics ``score_<name>``
    set_name: str  #: the set it learns (``AS``, ``RAS``, ``RA``); metrics ``<set>_iou_vs_grid`` in lower case
    seed_offset: int  #: the stage trains with ``seed + seed_offset``
    needs: tuple[str, ...]  #: stages whose frozen networks its target reads
    avoid: str  #: ``gbar`` (``min(g, l)``, eq. hbellman) or ``l`` (eq. vValue)
    reach: str | None  #: ``None`` (``-inf``: no reach term), ``H_g`` (eq. Def_Hg) or ``g`` (LCRL)
    grid_value: str  #: the tabular solution's value of the same equation
    grid_set: str  #: the tabular solution's set of the same equation

    @property
    def prefix(self) -> str:
        """The metrics' prefix: ``as``, ``ras``, ``ra``."""
        return self.set_name.lower()

    @property
    def kernel(self) -> bool:
        """Stage H: its claim is to stay in ``T ∩ C`` forever (its discount spares the positive side)."""
        return self.reach is None


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("H", "AS", 0, (), "gbar", None, "H_margin", "kernel"),
        Stage("V", "RAS", 1, ("H",), "l", "H_g", "V", "ras_set"),
        Stage("RA", "RA", 2, (), "l", "g", "V_RA", "ra_set"),
    )
}


def stage(name: str) -> Stage:
    """The record of stage ``name``, with an error that lists the stages."""
    try:
        return STAGES[name]
    except KeyError:
        raise ValueError(f"unknown stage {name!r}; valid: {', '.join(STAGES)}") from None
