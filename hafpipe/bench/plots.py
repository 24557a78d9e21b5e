"""Figures of the synthetic benchmark, after the paper's Figs. 2–3.

Every figure has one panel per regime (columns) and shows error (px) against
the point noise σ. Matplotlib with the Agg backend, written atomically.
"""
from __future__ import annotations

import io
from pathlib import Path

#: figure file → (title, methods, statistics shown as rows)
FIGURES = {
    "synthetic_methods.png": (
        "Rivals and proposed methods (Fig. 2)",
        ["OpenCV", "Norm DLT", "Norm 3PT", "Norm HA", "LM HA", "LM HA unweighted",
         "LM HA derived", "Norm HAF", "LM HAF", "LM HAF derived"],
        ("mean", "median"),
    ),
    "synthetic_ha.png": (
        "Variants of HA (Fig. 3, top)",
        ["OpenCV", "LIN HA", "Norm HA", "LM HA", "Norm HA unweighted", "LM HA unweighted",
         "LM HA derived"],
        ("mean", "median"),
    ),
    "synthetic_haf.png": (
        "Variants of HAF (Fig. 3, bottom)",
        ["Norm 3PT", "Norm HA", "LIN HAF", "Norm HAF", "LM HAF"],
        ("mean", "median"),
    ),
}

_STYLE = {
    "OpenCV": dict(color="black", marker="s"),
    "Norm DLT": dict(color="0.55", marker="x", linestyle=":"),
    "Norm 3PT": dict(color="tab:brown", marker="^"),
    "LIN HA": dict(color="tab:cyan", marker=".", linestyle=":"),
    "Norm HA": dict(color="tab:blue", marker="o"),
    "LM HA": dict(color="tab:blue", marker="o", linestyle="--", markerfacecolor="none"),
    "Norm HA unweighted": dict(color="tab:purple", marker="d"),
    "LM HA unweighted": dict(color="tab:purple", marker="d", linestyle="--",
                             markerfacecolor="none"),
    "LM HA derived": dict(color="tab:green", marker="*", linestyle="-."),
    "LM HAF derived": dict(color="tab:olive", marker="*", linestyle="-."),
    "LIN HAF": dict(color="tab:orange", marker=".", linestyle=":"),
    "Norm HAF": dict(color="tab:red", marker="v"),
    "LM HAF": dict(color="tab:red", marker="v", linestyle="--", markerfacecolor="none"),
}


def write_synthetic_plots(summary: dict, out_dir, regimes: dict) -> list[Path]:
    """Write the PNGs of :data:`FIGURES` from a benchmark summary.

    Parameters
    ----------
    summary : dict (regime, method label, σ) → dict(mean, median, …), as made
        by :func:`hafpipe.bench.synthetic.summarize`.
    out_dir : folder to write into.
    regimes : regime → title, in panel order
        (:data:`hafpipe.bench.synthetic.REGIMES`); those without data are left out.

    Returns
    -------
    list of the written paths.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.atomic import write_bytes_atomic

    sigmas = sorted({k[2] for k in summary})
    titles = regimes
    regimes = [r for r in titles if any(k[0] == r for k in summary)]
    written = []
    for name, (title, labels, stats) in FIGURES.items():
        fig, axes = plt.subplots(len(stats), len(regimes), figsize=(4.2 * len(regimes),
                                 3.3 * len(stats)), squeeze=False, sharex=True)
        for row, stat in enumerate(stats):
            for col, regime in enumerate(regimes):
                ax = axes[row, col]
                for lab in labels:
                    if (regime, lab, sigmas[0]) not in summary:
                        continue
                    y = [summary[regime, lab, s][stat] for s in sigmas]
                    ax.plot(sigmas, y, label=lab, markersize=4, linewidth=1.2,
                            **_STYLE.get(lab, {}))
                ax.set_ylim(bottom=0)
                ax.grid(alpha=0.3)
                if row == 0:
                    ax.set_title(f"{regime}: {titles[regime]}", fontsize=9)
                if row == len(stats) - 1:
                    ax.set_xlabel("point noise σ (px)")
                if col == 0:
                    ax.set_ylabel(f"{stat} transfer error (px)")
        handles, names = {}, []
        for ax in axes.ravel():
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in handles:
                    handles[lab] = h
                    names.append(lab)
        fig.legend([handles[n] for n in names], names, loc="lower center",
                   ncol=min(len(names), 8), fontsize=8, frameon=False)
        fig.suptitle(title, fontsize=11)
        fig.tight_layout(rect=(0, 0.06, 1, 0.97))
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        plt.close(fig)
        written.append(write_bytes_atomic(Path(out_dir) / name, buf.getvalue()))
    return written
