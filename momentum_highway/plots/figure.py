"""Figure plumbing shared by every plot: the Agg canvas, atomic PNG saving and the colours.

matplotlib's Agg canvas is used directly, never pyplot, so figures need no display, keep no
global state and are safe in worker processes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from momentum_highway.resultio import atomic_write

__all__ = ["CLASS_COLORS", "KIND_COLORS", "new_figure", "save_figure", "save_rgb_png"]

KIND_COLORS = {"motorcycle": "#ff8c00", "car": "#2878e6", "hgv": "#822896",
               "hgv_slow": "#b070c0", "stranded": "#787878"}
CLASS_COLORS = ("#ff8c00", "#2878e6", "#822896", "#444444")


def new_figure(figsize: tuple[float, float] = (7.0, 4.0)) -> Figure:
    """A matplotlib figure on its own Agg canvas, with the constrained layout.

    Parameters
    ----------
    figsize : tuple of float, default (7.0, 4.0)
        Width and height, inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save as PNG atomically, so a killed run never leaves half a figure.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        The PNG file.
    dpi : int, default 150
        Resolution, dots per inch.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    atomic_write(path, lambda fh: fig.savefig(fh, dpi=dpi, format="png"))
    return path


def save_rgb_png(frame: np.ndarray, path: str | os.PathLike) -> Path:
    """Save an H x W x 3 uint8 frame as a PNG, atomically.

    Parameters
    ----------
    frame : numpy.ndarray
        H x W x 3 (or more channels: the first three are kept), cast to uint8.
    path : str or os.PathLike
        The PNG file (its folder is created).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    imageio.imwrite(tmp, np.ascontiguousarray(np.asarray(frame)[..., :3], dtype=np.uint8),
                    format="png")
    os.replace(tmp, path)
    return path
