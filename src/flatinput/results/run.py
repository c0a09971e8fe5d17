"""The outcome of one closed-loop run, as every engine returns it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimulationResult", "require_pandas"]


@dataclass
class SimulationResult:
    """Trajectories and outcome of one closed-loop run.

    Arrays hold one entry per integrator step h (``u`` and ``u_f`` are the
    held values on the step that starts there) and end where the run ended;
    they never contain NaN.  ``u_f`` is recorded as 0 for the baseline
    controllers and where the flat input is undefined (p_f = 0, or no
    numeric phi^-1): ``warnings`` then says at how many samples and from when.

    Attributes
    ----------
    t, x, u, u_f, y, y_ref, error : numpy.ndarray
        Time, states (rows), input, flat input, output, reference, y* - y.
    status : str
        ``"ok"``, ``"left_domain"``, ``"singular"`` or ``"diverged"``.
    tracked : bool
        Status ``ok`` and the settled RMS error within the run's tolerance
        (``settings["tolerance"]``, see :class:`~flatinput.results.metrics.Tolerance`):
        a run can stay in the domain and not track.
    status_time : float or None
        When the status was first reached (None for ``"ok"``).
    message : str
        What happened, in words.
    metrics : dict
        See :meth:`flatinput.results.metrics.MetricSums.columns`.
    settings : dict
        The options the run used.
    warnings : list of str
        What the run noticed that did not stop it.
    compiled_run : CompiledRun or None
        On the compiled kernel (``engine="numba"``): the kernel's call that gave this
        result, as plain data (:class:`flatinput.engines.compiled_run.CompiledRun`),
        which makes the run again without the design; None on other engines.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_f: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    error: np.ndarray
    status: str
    status_time: float | None
    message: str
    metrics: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    tracked: bool = False
    compiled_run: object = field(default=None, repr=False, compare=False)

    @property
    def success(self) -> bool:
        """True when the run ended with status ``"ok"``."""
        return self.status == "ok"

    def to_dict(self) -> dict:
        """JSON-ready: ``t``, ``x`` (rows), ``u``, ``u_f``, ``y``, ``y_ref``, ``status``, ..."""
        return {"t": self.t.tolist(), "x": self.x.tolist(), "u": self.u.tolist(),
                "u_f": self.u_f.tolist(), "y": self.y.tolist(), "y_ref": self.y_ref.tolist(),
                "status": self.status, "status_time": self.status_time,
                "tracked": self.tracked,
                "message": self.message, "metrics": self.metrics, "settings": self.settings,
                "warnings": list(self.warnings)}

    def plot(self, path=None, title: str | None = None):
        """Output against reference, error, input and states (see
        :func:`flatinput.results.plotting.plot_run`): shown inline in a notebook, written to
        ``path`` when given.  Returns the ``matplotlib.figure.Figure``."""
        from .plotting import plot_run     # matplotlib only when a figure is drawn
        return plot_run(self, path, title)

    def to_pandas(self):
        """The trajectories as a ``pandas.DataFrame`` indexed by t: the states by name,
        ``u``, ``u_f``, ``y``, ``y_ref``, ``error`` (pandas is optional)."""
        pd = require_pandas()
        names = self.settings.get("states") or [f"x{i + 1}" for i in range(self.x.shape[1])]
        columns = {name: self.x[:, i] for i, name in enumerate(names)}
        columns.update(u=self.u, u_f=self.u_f, y=self.y, y_ref=self.y_ref, error=self.error)
        return pd.DataFrame(columns, index=pd.Index(self.t, name="t"))

    def _repr_html_(self) -> str:
        """A notebook's view: status, verdict and the metrics as a table."""
        import html
        when = "" if self.status_time is None else f" at t = {self.status_time:.4g}"
        rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(_short(v))}</td></tr>"
                       for k, v in self.metrics.items())
        return (f"<p><b>{html.escape(self.status)}</b>{when}: {html.escape(self.message)}; "
                f"tracked: {'yes' if self.tracked else 'no'}</p><table>{rows}</table>")


def _short(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def require_pandas():
    """The pandas module, or an ImportError that says how to get it."""
    try:
        import pandas
    except ImportError:
        raise ImportError("to_pandas() needs pandas: pip install pandas") from None
    return pandas
