"""What the tubes' certificate covers, and at what cost, by start-box width and generator cap.

    python benchmarks/certify_tubes.py RUN_DIR [--env vtol] [--widths 0.002 0.0002]
                                       [--generators 64] [--starts 100] [--steps 500]

``RUN_DIR``: a trained run (its best stage-H and stage-V checkpoints; ``env=custom`` problems:
``--problem module:Class``). ``stage=certify``'s tubes (``ras_torchrl/verification/tubes.py``)
from ``--starts`` boxes centred on uniform states of the learned RAS set: the shares of boxes
certified to reach ``T`` safely (and how many of them start in it), to do the RAS task over the
horizon and with no horizon, the tubes' median width (largest over the dimensions) at a few
steps (inf: every tube had left ``C`` before, so none was bounded that far), and the seconds.
Torch's threads (``--threads`` to set them).
"""

from __future__ import annotations

import torch
from certify_scale import learned_run, run_parser

from ras_torchrl.verification.tubes import certify_tubes

STEPS_SHOWN = (1, 5, 10, 20)


def main() -> None:
    parser = run_parser(__doc__.splitlines()[0], "vtol")
    parser.add_argument("--widths", type=float, nargs="+", default=[0.002, 0.0002])
    parser.add_argument("--generators", type=int, nargs="+", default=[64])
    parser.add_argument("--starts", type=int, default=100)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    problem, policy, inside = learned_run(args)
    centres = inside[: args.starts]
    in_target = (problem.target_margin(centres) > 0).float().mean()
    print(f"{problem.name}, torch {torch.__version__}, {torch.get_num_threads()} threads, {len(centres)} "
          f"start boxes ({float(in_target):.2f} with their centre in T), {args.steps} steps")  # fmt: skip
    widths = " ".join(f"{f'width@{s}':>9}" for s in STEPS_SHOWN)
    print(f"{'width':>7} {'gens':>5} {'reach':>6} {'horizon':>8} {'forever':>8} {'entry med':>9} "
          f"{widths} {'s':>6}")  # fmt: skip
    half_box = (problem.sample_high - problem.sample_low).double() / 2
    for width in args.widths:
        for generators in args.generators:
            half = width * half_box
            cert = certify_tubes(problem, policy, centres - half, centres + half, args.steps, generators)
            reached = cert.entry <= args.steps
            entry = f"{float(cert.entry[reached].float().median()):>9.0f}" if reached.any() else f"{'-':>9}"
            spread = " ".join(f"{float(cert.width[s].max()):>9.3f}" for s in STEPS_SHOWN if s <= args.steps)
            print(
                f"{width:>7} {generators:>5} {float(reached.float().mean()):>6.3f} "
                f"{float(cert.horizon.float().mean()):>8.3f} {float(cert.forever.float().mean()):>8.3f} "
                f"{entry} {spread} {cert.seconds:>6.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
