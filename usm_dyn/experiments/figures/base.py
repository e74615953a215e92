"""What every figure shares: a new figure, and its atomic save as PNG.

The figures are made with :class:`matplotlib.figure.Figure` directly, never
through ``pyplot``, so that making one changes no global state: not the
backend of a notebook that imports this package, not pyplot's list of open
figures. A bare figure renders PNG with Agg.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from usm_dyn.storage import write_atomic


def subplots(nrows: int = 1, ncols: int = 1, **kwargs):
    """``(figure, axes)`` as :func:`matplotlib.pyplot.subplots` gives them, without pyplot
    (``figsize`` and ``layout`` go to the figure, the rest to :meth:`Figure.subplots`)."""
    fig = Figure(figsize=kwargs.pop("figsize", None), layout=kwargs.pop("layout", None))
    return fig, fig.subplots(nrows, ncols, **kwargs)


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Save ``fig`` as a PNG (120 dpi) atomically: temporary file, then rename."""
    return write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=120))
