"""The time study's figure (study.png): Mitsuba's error against spp and seconds beside the Phong fit's."""

from __future__ import annotations

import math

from .figure import pyplot, save_figure, timed


@timed
def plot_study(study: dict, path: str) -> bytes:
    """Error against time, log-log: the reference as spp grows, with its fit, and the caster at each k."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.24, 3.6))
    ax = axes[0]
    ref = study["reference"]
    t = [r["seconds"] for r in ref]
    e = [r["mse"] for r in ref]
    ax.loglog(t, e, "o-", label=f"Mitsuba {study['integrator']} (MSE slope vs spp {study['reference_fit']['slope']:.2f})")
    for r in ref:
        ax.annotate(str(r["spp"]), (r["seconds"], r["mse"]), fontsize=6)
    cas = study["caster"]
    ax.loglog([r["seconds"] for r in cas], [r["mse"] for r in cas], "s-", label="phongval Phong fit, k = 1, 2, 4, 8")
    c = study["crossover"]
    if math.isfinite(c["seconds"]) and c["seconds"] > 0:
        ax.axhline(c["phong_mse"], color="grey", ls="--", lw=0.8)
        ax.axvline(c["seconds"], color="grey", ls=":", lw=0.8)
    ax.set_xlabel("seconds")
    ax.set_ylabel("MSE against the converged reference")
    ax.legend(fontsize=7)
    ax = axes[1]
    opt = study["optimizer"]
    ax.loglog([r["seconds"] for r in opt], [max(r["neg_loglike_gap"], 1e-12) for r in opt], "o-",
              label="optimum: -log L gap")
    ax.set_xlabel("fit seconds")
    ax.set_ylabel("-log L above the best")
    ax2 = ax.twinx()
    post = study["posterior"]
    ax2.semilogx([r["seconds"] for r in post], [r["ci68_width"] for r in post], "s-", color="C1",
                 label=f"posterior 68% width of {post[0]['parameter']}")
    ax2.set_ylabel("68% interval width", color="C1")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)
