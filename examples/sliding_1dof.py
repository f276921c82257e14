"""CASC on a 1-DOF nonlinear plant: no adaptation, tracking-only, composite.

Plant ``x_ddot = a1 |x_dot| x_dot + a2 sin(x) + b u + d(t)`` (a1, a2, b unknown to the
controller, f_bar = 0) tracking a sum of sinusoids; see ``tubefly.demos.sliding_1dof``.

    MPLBACKEND=Agg python examples/sliding_1dof.py --out out/sliding_1dof

writes ``sliding_1dof.png`` (tracking error with +-Phi/lambda, s with +-Phi, estimates
against the truth) and prints a summary per mode. ``--show`` opens the window instead.
The default disturbance (``--D 0.5``) enters the prediction error, so the composite
estimates fluctuate about the truth; ``--D 0`` shows them converge.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from tubefly.demos.sliding_1dof import Adaptation, Demo1DofResult, Gains1Dof, simulate_1dof

COLORS = {
    Adaptation.NONE: "tab:gray",
    Adaptation.TRACKING: "tab:blue",
    Adaptation.COMPOSITE: "tab:red",
}


def summarize(r: Demo1DofResult) -> str:
    """One line: tube violations after entry, final estimate errors, time to 5 %."""
    k0 = r.entry_index()
    tube = r.phi / r.lam
    if k0 is None:
        entry = "s never enters the layer"
    else:
        left = int(np.sum(np.abs(r.s[k0:]) > r.phi[k0:] + 1e-9))
        entry = f"enters at {r.t[k0]:.2f} s, leaves on {left} samples"
    tail = r.t >= r.t[-1] / 2
    worst = float(np.max(np.abs(r.x_err[tail]) / tube[tail]))
    err = ", ".join(f"{n} {e:.1%}" for n, e in zip(r.names, r.relative_error()[-1], strict=True))
    t5 = r.time_to_within(0.05)
    t5_txt = "never" if math.isinf(t5) else f"{t5:.2f} s"
    return (
        f"{r.adaptation.value:>9}: layer {entry}; max|x~|/(Phi/lambda) over 2nd half "
        f"{worst:.2f}; final errors {err}; within 5 % after {t5_txt}"
    )


def plot(results: list[Demo1DofResult], out: Path | None) -> None:
    """Tracking error with the tube, s with the layer, estimates against the truth."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(5, 1, figsize=(9, 12), sharex=True)
    r0 = results[0]
    ax[0].fill_between(r0.t, -r0.phi / r0.lam, r0.phi / r0.lam, color="0.85", label="±Φ/λ")
    ax[1].fill_between(r0.t, -r0.phi, r0.phi, color="0.85", label="±Φ")
    for r in results:
        c = COLORS[r.adaptation]
        ax[0].plot(r.t, r.x_err, color=c, lw=0.8, label=r.adaptation.value)
        ax[1].plot(r.t, r.s, color=c, lw=0.8, label=r.adaptation.value)
        for j in range(3):
            ax[2 + j].plot(r.t, r.estimates[:, j], color=c, lw=0.9, label=r.adaptation.value)
    for j in range(3):
        ax[2 + j].axhline(r0.truth[j], color="k", ls="--", lw=0.8, label="truth")
        ax[2 + j].set_ylabel(f"{r0.names[j]} estimate")
    lim = 5.0 * float(np.max(r0.phi))
    ax[0].set_ylim(-lim / r0.lam, lim / r0.lam)
    ax[1].set_ylim(-lim, lim)
    ax[0].set_ylabel("x~ = x - x_d")
    ax[1].set_ylabel("s (3)")
    ax[-1].set_xlabel("t [s]")
    for a in ax:
        a.legend(loc="upper right", fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle("CASC, 1-DOF: x'' = a1|x'|x' + a2 sin x + b u + d")
    fig.tight_layout()
    if out is None:
        plt.show()
    else:
        out.mkdir(parents=True, exist_ok=True)
        fig.savefig(out / "sliding_1dof.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Parse flags, simulate the selected modes, plot and print the summary."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=None, help="directory for sliding_1dof.png")
    p.add_argument("--show", action="store_true", help="show the figure instead of saving")
    p.add_argument(
        "--adaptation",
        choices=[*[m.value for m in Adaptation], "all"],
        default="all",
        help="mode to simulate (default: all three)",
    )
    p.add_argument("--T", type=float, default=20.0, help="duration, s")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s")
    p.add_argument("--seed", type=int, default=0, help="seed of the random disturbance")
    p.add_argument("--D", type=float, default=0.5, help="disturbance bound |d| <= D")
    p.add_argument(
        "--K", type=float, default=None, help="constant K (default: state-dependent bound)"
    )
    args = p.parse_args(argv)
    if args.out is None and not args.show:
        p.error("give --out DIR or --show")

    modes = list(Adaptation) if args.adaptation == "all" else [Adaptation(args.adaptation)]
    results = [
        simulate_1dof(
            adaptation=m,
            T=args.T,
            dt=args.dt,
            seed=args.seed,
            disturbance_bound=args.D,
            gains=Gains1Dof(K=args.K),
        )
        for m in modes
    ]
    r0 = results[0]
    truth = ", ".join(f"{n} = {v:.4f}" for n, v in zip(r0.names, r0.truth, strict=True))
    print(f"truth: {truth}")
    for r in results:
        print(summarize(r))
    plot(results, None if args.show else args.out)
    if args.out is not None and not args.show:
        print(f"figure: {args.out / 'sliding_1dof.png'}")


if __name__ == "__main__":
    main()
