"""Figures of a run from its metrics log: ``loss.png`` (both stages) and ``diagnostics.png`` (Stage 1)."""
from __future__ import annotations

import json
from pathlib import Path

LOSS_PNG, DIAG_PNG = "loss.png", "diagnostics.png"
LOSS_KEYS = ("loss", "idm", "fdm", "policy")
DIAG_KEYS = (("effective_rank", "effective rank"), ("top1_energy", "top-1 energy share"),
             ("top5_energy", "top-5 energy share"), ("token_cosine", "mean token cosine"),
             ("future_mse", "future-latent MSE"))


def read_metrics(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _smooth(values: list[float], window: int) -> list[float]:
    """Trailing mean, so a noisy per-step loss still shows its trend."""
    out, acc = [], 0.0
    for i, v in enumerate(values):
        acc += v
        if i >= window:
            acc -= values[i - window]
        out.append(acc / min(i + 1, window))
    return out


def write_plots(run: Path, metrics: list[dict]) -> list[Path]:
    """Write the figures for ``metrics`` into ``run``; returns the files written."""
    if not metrics:
        return []
    import matplotlib
    matplotlib.use("Agg")          # headless; never opens a display
    import matplotlib.pyplot as plt

    written = []
    steps = [m["step"] for m in metrics]
    window = max(1, len(metrics) // 50)
    fig, (ax_loss, ax_lr) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, height_ratios=(3, 1))
    for key in LOSS_KEYS:
        if key in metrics[0]:
            ax_loss.plot(steps, _smooth([m[key] for m in metrics], window), label=key)
    ax_loss.set_yscale("log")
    ax_loss.set_ylabel(f"loss (trailing mean of {window})")
    ax_loss.legend()
    ax_loss.set_title(f"{run.name}: stage {metrics[0].get('stage', '?')}")
    for name in metrics[0]["lr"]:
        ax_lr.plot(steps, [m["lr"][name] for m in metrics], label=name)
    ax_lr.set_yscale("log")
    ax_lr.set_ylabel("learning rate")
    ax_lr.set_xlabel("optimiser step")
    ax_lr.legend(fontsize=7, ncol=3)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.95, bottom=0.08, hspace=0.08)   # tight_layout: 2x slower; log ticks need 0.13
    fig.savefig(run / LOSS_PNG, dpi=110)
    plt.close(fig)
    written.append(run / LOSS_PNG)

    diag = [m for m in metrics if "diagnostics" in m]
    if diag:
        fig, axes = plt.subplots(1, len(DIAG_KEYS), figsize=(4 * len(DIAG_KEYS), 3.2))
        for ax, (key, label) in zip(axes, DIAG_KEYS):
            ax.plot([m["step"] for m in diag], [m["diagnostics"][key] for m in diag], marker=".")
            ax.set_title(label)
            ax.set_xlabel("optimiser step")
        fig.suptitle(f"{run.name}: future-latent collapse diagnostics")
        fig.subplots_adjust(left=0.04, right=0.99, top=0.8, bottom=0.16, wspace=0.3)
        fig.savefig(run / DIAG_PNG, dpi=110)
        plt.close(fig)
        written.append(run / DIAG_PNG)
    return written
