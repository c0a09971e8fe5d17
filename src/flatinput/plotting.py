"""Figures of closed-loop runs (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")  # headless: figures are written to files
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_run", "plot_family"]


def _mark_end(ax, result):
    if result.status != "ok" and result.status_time is not None:
        ax.axvline(result.status_time, color="red", linestyle=":", linewidth=1)


def plot_run(result, path: str | Path | None = None, title: str | None = None):
    """Output vs reference, error, input and the states of one run.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path, optional
        Where to write the figure (PNG, PDF, ...); the figure is returned either way.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(result.t, result.y_ref, "k--", label="y*")
    axes[0].plot(result.t, result.y, label="y")
    axes[0].set_ylabel("output")
    axes[0].legend(loc="best")
    axes[1].plot(result.t, result.error)
    axes[1].set_ylabel("y* - y")
    axes[2].step(result.t, result.u, where="post")
    axes[2].set_ylabel("u")
    names = result.settings.get("states") or [f"x{i + 1}" for i in range(result.x.shape[1])]
    for i, name in enumerate(names):
        axes[3].plot(result.t, result.x[:, i], label=name)
    axes[3].set_ylabel("states")
    axes[3].legend(loc="best", fontsize="small")
    axes[3].set_xlabel("t")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        _mark_end(ax, result)
    fig.suptitle(title or f"{result.settings.get('model', '')}: {result.status}")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_family(results: Sequence, labels: Sequence[str], path: str | Path | None = None,
                state_index: int | None = None, title: str = ""):
    """Outputs (and one internal state) of several runs in one figure."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for result, label in zip(results, labels):
        line, = axes[0].plot(result.t, result.y, label=f"{label} ({result.status})")
        axes[0].plot(result.t, result.y_ref, "--", color=line.get_color(), linewidth=0.8)
        axes[1].step(result.t, result.u, where="post", color=line.get_color())
        if state_index is not None:
            axes[2].plot(result.t, result.x[:, state_index], color=line.get_color())
        if result.status != "ok" and result.status_time is not None:
            axes[0].plot(result.t[-1], result.y[-1], "x", color=line.get_color())
    axes[0].set_ylabel("y (dashed: y*)")
    axes[0].legend(loc="best", fontsize="small")
    axes[1].set_ylabel("u")
    axes[2].set_ylabel(f"x{state_index + 1}" if state_index is not None else "")
    axes[2].set_xlabel("t")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
