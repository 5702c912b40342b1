"""Exact bounds on the VTOL's stage-H kernel, and a learned kernel against them (issue 9, point 4)

    python benchmarks/vtol_kernel_bounds.py [--h-checkpoint <run dir or H .pt>] [--samples 200000]

Prints (``ras_torchrl/verification/vtol_kernel.py`` has the reasoning):

1. the collision analysis: how close the building, the domain's walls and the two other VTOLs
   can come to the target ball T, and the share of the other VTOLs' sampling box (= the share of
   T-states) from which one of them can come within its safety distance of a point of T;
2. the ego's per-axis kernels (exact polygons) and the shares of T of the outer bound (every
   axis in the kernel of ``[-rbar, rbar]``) and of the inner bound (a union of box kernels inside
   the ball, others clear of the box), and a rollout check of the inner bound;
3. with ``--h-checkpoint``: the learned kernel ``H_g > 0``'s share of T, its precision against
   the outer bound and its recall of the inner bound.

T-states: the ego's position uniform in the ball, everything else uniform in its sampling box.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from envs import get_problem
from ras_torchrl.verification import vtol_kernel as vk


def collision_report(p, samples: int, seed: int) -> dict:
    two_r = 2 * p.vtol_radius
    clearance = p.target_radius + two_r
    print(f"1. collisions with an ego inside T (ball of radius {p.target_radius} around {p.target_center})")
    clear = vk.static_clearances(p)
    print(
        f"   building (safety distance r_b + r_d = {p.building_radius + p.vtol_radius:.2f}): clears T by "
        f"{clear['building']:.3f} more; domain walls: by {clear['domain_xy']:.3f} (x, y), "
        f"{clear['domain_z']:.3f} (z): never"
    )
    share = vk.collision_share(p, samples, seed)
    for body in (1, 2):
        reach = [vk.axis_reach(p, body, axis, n=21) for axis in range(3)]
        ranges = ", ".join(f"{'xyz'[a]} in [{r['min']:.3f}, {r['max']:.3f}]" for a, r in enumerate(reach))
        bound = share[body]["center_distance_bound"]
        print(f"   VTOL {body}: its coordinates sweep {ranges} over all time, from every start")
        if share[body]["share"] == 0.0:
            print(
                f"     so ||p_{body}|| >= {bound:.3f} > rbar + 2 r_d = {clearance:.2f} at every step: never"
            )
            continue
        c, s = share["corners"][body], share[body]
        print(
            f"     ||p_{body}|| >= {bound:.3f} only, < rbar + 2 r_d = {clearance:.2f}: only nearly true. "
            f"A start can reach within {clearance:.2f} of the centre only from\n"
            f"     {'xyz'[c.axis]} in [{c.p_from:.3f}, {c.p_to:.3f}], v_{'xyz'[c.axis]} in "
            f"[{c.v_from:.3f}, {c.v_to:.3f}] ({100 * c.fraction:.2f} % of that axis's box); "
            f"{s['samples']} such starts simulated exactly:"
        )
        lo, hi = s["hit_box"]
        span = ", ".join(
            f"{name} in [{lo[i]:+.3f}, {hi[i]:+.3f}]"
            for name, i in (("x", 12), ("y", 13), ("z", 14), ("v_x", 15))
        )
        print(
            f"     {s['hits']} come within {two_r:.2f} of T (closest: {s['min_distance']:.3f} from T, "
            f"{two_r - s['min_distance']:.3f} inside the safety distance); they start at {span}"
        )
        print(
            f"     share of VTOL {body}'s sampling box (= of T-states): {s['share']:.2e} "
            f"+- {s['standard_error']:.1e}"
        )
    print(
        f"   either VTOL: {share['either']:.2e} of T-states; elsewhere the kernel of T ∩ C is the ego's own"
    )
    return share


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--h-checkpoint", help="stage-H run directory or checkpoint of the VTOL")
    parser.add_argument("--hg-threshold", type=float, help="kernel threshold (default: the checkpoint's)")
    parser.add_argument("--samples", type=int, default=200_000, help="T-states for the shares")
    parser.add_argument("--grid", type=int, default=100, help="half-widths per axis for the inner bound")
    parser.add_argument("--rollouts", type=int, default=2000, help="inner-bound states rolled out")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    p = get_problem("vtol")
    start = time.perf_counter()
    collision_report(p, args.samples, args.seed)

    kernels = vk.EgoKernels.build(p, args.grid)
    print(f"2. the ego's per-axis game (dt {p.dt}, u in [-{p.u_max}, {p.u_max}], wind {p.d_max} on x, y)")
    for name, family, axis in (("x, y", kernels.outer[0], 0), ("z", kernels.outer[1], 2)):
        rec = family.recursions[0]
        print(
            f"   {name}: kernel of [-{p.target_radius}, {p.target_radius}]: {len(rec.polygon)}-gon, area "
            f"{rec.area:.4f} of {2 * p.target_radius * 2 * p.ego_speed_max:.1f}, exact after "
            f"{rec.iterations} steps; |v| <= {family.max_abs_speed():.3f} there "
            f"(bound {vk.braking_speed_bound(p, axis, p.target_radius):.3f}): the speed clip at "
            f"{p.ego_speed_max} is inactive (margin {vk.clip_inactive_margin(p, axis, p.target_radius):.3f})"
        )
    x = vk.sample_target_states(p, args.samples, args.seed)
    b = vk.kernel_bounds(p, x, kernels)
    nested = int((b.inner & ~b.outer).sum())
    print(f"   shares of {args.samples} T-states:")
    print(f"     outer bound (every axis in its kernel of [-rbar, rbar]): {b.outer.mean():.4f}")
    print(
        f"     inner bound (union of box kernels, {len(kernels.grid[0].half_widths)} half-widths per axis): "
        f"{b.inner.mean():.4f} (boxes alone {b.inner_boxes.mean():.4f}; inner outside outer: {nested})"
    )
    print(
        f"     another VTOL can come within 2 r_d of T: {b.can_collide.any(1).mean():.2e}; "
        f"in the outer bound and so: {(b.can_collide.any(1) & b.outer).mean():.2e}"
    )
    if args.rollouts:
        rollout_report(p, b, args.rollouts, args.seed)

    if args.h_checkpoint:
        res = vk.compare_learned_kernel(p, args.h_checkpoint, b, args.hg_threshold)
        print(f"3. learned kernel H_g > 0 ({res['path']}, threshold {res['threshold']})")
        print(f"   share of T: {res['share']:.4f} (outer {b.outer.mean():.4f}, inner {b.inner.mean():.4f})")
        print(
            f"   precision vs the outer bound: {res['precision_outer']:.4f} "
            f"(claimed outside it, surely wrong: {res['claimed_outside_outer']:.4f} of T)"
        )
        print(
            f"   recall of the inner bound: {res['recall_inner']:.4f} "
            f"(inner-bound states not claimed, surely missed: {res['inner_not_claimed']:.4f} of T)"
        )
    print(f"({time.perf_counter() - start:.0f} s)")


def rollout_report(p, b: vk.Bounds, n: int, seed: int, steps: int = 200) -> None:
    """Inner-bound states under the per-axis braking law, against three winds."""
    states = b.x[b.inner][:n]
    rng = np.random.default_rng(seed)
    winds = {
        "outward": lambda z: vk.outward_wind(p, z),
        "along v": lambda z: p.d_max * np.where(z[:, 3:5] >= 0, 1.0, -1.0),
        "random vertex": lambda z: p.d_max * rng.choice([-1.0, 1.0], size=(len(z), 2)),
    }
    kept = []
    for name, wind in winds.items():
        z, ok = states.copy(), np.ones(len(states), dtype=bool)
        for _ in range(steps):
            z = vk.step(p, z, vk.braking_control(p, z, gain=2.0), wind(z))
            zt = torch.as_tensor(z)
            ok &= ((p.target_margin(zt) > 0) & (p.safety_margin(zt) > 0)).numpy()
        kept.append(f"{name} {ok.mean():.4f}")
    print(
        f"   {len(states)} inner-bound states under braking (u = clip((-2 p - v) / dt)), {steps} steps, "
        f"share kept in T ∩ C: {', '.join(kept)}"
    )


if __name__ == "__main__":
    main()
