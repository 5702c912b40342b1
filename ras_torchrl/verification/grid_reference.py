"""The grid's exact sets as references for the learned ones (2-D and 3-D problems).

The tabular solution (:mod:`ras_torchrl.tabular`) solves the same equations on a grid; here its
sets become membership tests at any state, and the learned values are sampled at its nodes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ..networks import StageNetworks
from ..tabular import policies
from ..targets import transform_hg


def grid_sets(ref) -> dict[str, Callable[[torch.Tensor], torch.Tensor]]:
    """Membership of the grid's AS, RAS and RA sets at any states (the sets of ``sets.png``)."""
    return {
        "AS": lambda x: policies.in_kernel(ref, x),
        "RAS": lambda x: policies.value_at(ref, "V", x) > 0,
        "RA": lambda x: policies.value_at(ref, "V_RA", x) > 0,
    }


def learned_values_on_grid(
    ref, h_nets: StageNetworks, v_nets: StageNetworks, ra_nets: StageNetworks | None, hg_threshold: float
) -> dict[str, np.ndarray]:
    """The learned ``H_margin``, ``H``, ``H_g``, ``V`` (and ``V_RA``) at the grid's nodes, in its
    shape, with its axes (``axis_<i>``): the arrays of ``values.npz``."""
    nodes = ref.grid.points().to(next(v_nets.parameters()).device)
    h = h_nets.value()(nodes).squeeze(-1)  # margin form: H = min(H_margin, 0)
    arrays = {
        "H_margin": h,
        "H": h.clamp(max=0),
        "H_g": transform_hg(h, ref.problem.target_margin(nodes), hg_threshold),
        "V": v_nets.value()(nodes).squeeze(-1),
    }
    if ra_nets is not None:
        arrays["V_RA"] = ra_nets.value()(nodes).squeeze(-1)
    out = {k: v.reshape(ref.H.shape).cpu().numpy() for k, v in arrays.items()}
    for i, axis in enumerate(ref.grid.axes):
        out[f"axis_{i}"] = axis.cpu().numpy()
    return out
