"""Figures of closed-loop runs (matplotlib).

No backend is forced: figures show inline in a notebook, and matplotlib falls
back to its file-only backend where there is no display (set ``MPLBACKEND=Agg``
in CI to be sure).  Functions given a path write the figure there and close it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib.pyplot as plt
from matplotlib.backend_bases import FigureCanvasBase

from ..errors import FileError
from ..support.files import atomic_write, writable

__all__ = ["plot_run", "plot_family", "plot_inversion", "save", "figure_path"]


def figure_path(path: str | Path) -> Path:
    """``path`` as a figure :func:`save` can write (a format matplotlib writes, its
    folder there), else a FileError naming it: commands ask before their work."""
    path = Path(path)
    writable(path)
    formats = FigureCanvasBase.get_supported_filetypes()      # (every canvas's list)
    if path.suffix.lstrip(".").lower() not in formats:
        raise FileError(f"cannot write a figure as '{path.suffix or path.name}'; use one of "
                        + ", ".join("." + f for f in sorted(formats)), field=str(path))
    return path


def save(fig, path: str | Path, dpi: int = 110) -> None:
    """Write ``fig`` to ``path`` atomically (format from the suffix) and close it.

    Raises
    ------
    FileError
        If the suffix names no format matplotlib writes, or the folder is missing.
    """
    try:
        atomic_write(figure_path(path), lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)


def _plain(text: str) -> str:
    """User text (a model's name, a title) shown as written: '$' would start mathtext,
    which raises on a malformed formula."""
    return str(text).replace("$", r"\$")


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
    fig.suptitle(_plain(title or f"{result.settings.get('model', '')}: {result.status}"))
    fig.tight_layout()
    if path is not None:
        save(fig, path, dpi=110)
    return fig


def plot_inversion(inversion, path: str | Path | None = None, title: str | None = None,
                   states: Sequence[str] | None = None):
    """The reference, the bounded input u*(t) and the state x*(t) of a stable inversion,
    with where the reference moves shaded (what comes before is pre-actuation).

    Parameters
    ----------
    inversion : StableInversion
    path : str or Path, optional
        Where to write the figure; it is returned either way.
    title : str, optional
    states : sequence of str, optional
        The state names of the legend.

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows = 3 if inversion.x is not None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.3 * rows + 0.8), sharex=True)
    axes[0].plot(inversion.t, inversion.y[:, 0], "k")
    axes[0].set_ylabel("y*")
    axes[1].plot(inversion.t, inversion.u[:, 0])
    axes[1].set_ylabel("u*")
    if inversion.x is not None:
        names = states or [f"x{i + 1}" for i in range(inversion.x.shape[1])]
        for i, name in enumerate(names):
            axes[2].plot(inversion.t, inversion.x[:, i], label=name)
        axes[2].set_ylabel("x*")
        axes[2].legend(loc="best", fontsize="small")
    for ax in axes:
        ax.axvspan(*inversion.t_span, color="0.9", zorder=0)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t  (shaded: the reference moves; before it, pre-actuation)")
    fig.suptitle(_plain(title or "stable inversion"))
    fig.tight_layout()
    if path is not None:
        save(fig, path, dpi=110)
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
    fig.suptitle(_plain(title))
    fig.tight_layout()
    if path is not None:
        save(fig, path, dpi=110)
    return fig


_STATUS_COLORS = {"ok": "#2ca02c", "left_domain": "#ff7f0e", "singular": "#9467bd",
                  "diverged": "#d62728", "failed": "#7f7f7f"}


def region_grid(table: dict, x: str, y: str, value: str):
    """Arrange a sweep table on the grid of two swept names.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, numpy.ndarray)
        The sorted x values, y values and a (len(y), len(x)) array of ``value``
        (object dtype for ``status``); missing cells are None/NaN.
    """
    import numpy as np

    xs, ys = np.unique(table[x]), np.unique(table[y])
    dtype = object if value == "status" else float
    grid = np.full((len(ys), len(xs)), None if dtype is object else np.nan, dtype=dtype)
    ix = {v: i for i, v in enumerate(xs)}
    iy = {v: i for i, v in enumerate(ys)}
    for a, b, v in zip(table[x], table[y], table[value]):
        grid[iy[b], ix[a]] = v
    return xs, ys, grid


def _cell_extent(xs, ys):
    """imshow extent that centres each cell on its value (uniform spacing assumed)."""
    def edges(v):
        step = (v[-1] - v[0]) / (len(v) - 1) if len(v) > 1 else 1.0
        return v[0] - step / 2, v[-1] + step / 2
    return [*edges(xs), *edges(ys)]


def plot_region_maps(tables: dict, x: str, y: str, value: str = "status",
                     path: str | Path | None = None, title: str = ""):
    """Side-by-side heatmaps of ``status`` or an error metric over two swept names.

    Parameters
    ----------
    tables : dict of label -> sweep table
    x, y : str
        Swept names on the axes.
    value : str
        ``"status"`` (categorical) or a metric such as ``"final_error"`` (log colour;
        runs that did not end ``ok`` are grey).

    In ``status`` maps, an ``ok`` run of a table with a ``tracked`` column that
    did not track is drawn as "ok, not tracked".
    """
    import numpy as np
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.patches import Patch

    count = len(tables)
    fig, axes = plt.subplots(1, count, figsize=(3.2 * count + 1, 3.6), squeeze=False,
                             sharey=True)
    verdicts = all("tracked" in table for table in tables.values())
    labels = list(_STATUS_COLORS) + (["ok, not tracked"] if verdicts else [])
    colors = list(_STATUS_COLORS.values()) + (["#bcbd22"] if verdicts else [])
    image = None
    for ax, (label, table) in zip(axes[0], tables.items()):
        xs, ys, grid = region_grid(table, x, y, value)
        extent = _cell_extent(xs, ys)
        if value == "status":
            codes = np.full(grid.shape, np.nan)
            for i, name in enumerate(_STATUS_COLORS):
                codes[grid == name] = i
            if verdicts:
                _, _, followed = region_grid(table, x, y, "tracked")
                codes[(grid == "ok") & (followed != 1.0)] = len(_STATUS_COLORS)
            ax.imshow(codes, origin="lower", aspect="auto", extent=extent, interpolation="nearest",
                      cmap=ListedColormap(colors), vmin=-0.5, vmax=len(colors) - 0.5)
        else:
            _, _, status = region_grid(table, x, y, "status")
            shown = np.where(status == "ok", np.maximum(grid.astype(float), 1e-16), np.nan)
            cmap = plt.get_cmap("viridis").with_extremes(bad="#cccccc")
            image = ax.imshow(shown, origin="lower", aspect="auto", extent=extent,
                              interpolation="nearest", cmap=cmap, norm=LogNorm(1e-8, 1))
        ax.set_title(label, fontsize="small")
        ax.set_xlabel(x)
    axes[0][0].set_ylabel(y)
    if value == "status":
        fig.legend(handles=[Patch(color=c, label=l) for c, l in zip(colors, labels)],
                   loc="lower center", ncol=len(labels), fontsize="small")
        fig.subplots_adjust(bottom=0.28, top=0.82)   # room for the legend and the title
    elif image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label=f"{value} (grey: not ok)")
    fig.suptitle(_plain(title or value))
    if path is not None:
        save(fig, path, dpi=100)
    return fig
