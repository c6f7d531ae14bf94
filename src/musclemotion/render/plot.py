"""Muscle lengths and activation over time, as a matplotlib figure (PNG, SVG or PDF).

Three panels sharing the time axis (seconds from the take's first frame): the
musculotendon length (cm), its change from the anatomical rest pose (strain, %) and the
activation (0..1).  One colour per muscle; right side solid, left side dashed.  Muscles
with several segments (deltoid, pectoralis major) show the mean over their segments with
the range of the segments shaded.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from ..atomic import atomic_path
from ..errors import MusclemotionError
from ..muscles.states import MuscleStates

#: output suffixes matplotlib writes for us
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def check_plot_suffix(path: str | os.PathLike[str]) -> str:
    """The suffix of ``path`` if it is one of :data:`PLOT_SUFFIXES`, else MusclemotionError."""
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    if suffix not in PLOT_SUFFIXES:
        raise MusclemotionError(f"plot must end in {', '.join(PLOT_SUFFIXES)}, got "
                                f"{suffix or 'no suffix'}", file=path)
    return suffix


def plot_muscles(states: MuscleStates, path: str | os.PathLike[str], *,
                 muscles: Sequence[str] | None = None, title: str = "",
                 dpi: int = 120) -> None:
    """Draw lengths, strain and activation of ``muscles`` (default all) over time and save
    the figure to ``path`` atomically (format from the suffix)."""
    check_plot_suffix(path)
    names = tuple(muscles) if muscles else states.muscles
    unknown = [m for m in names if m not in states.muscles]
    if unknown:
        raise MusclemotionError(f"unknown muscle(s) {', '.join(unknown)}; choose from "
                                f"{', '.join(states.muscles)}")
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t = states.times_s
    colours = matplotlib.colormaps["tab10"]
    for i, muscle in enumerate(names):
        colour = colours(i % 10)
        for side, style in (("right", "-"), ("left", "--")):
            rows = states.rows(side=side, muscle=muscle)
            if not rows:
                continue
            label = f"{muscle} ({side})" if side == "right" else None
            for ax, values, scale in ((axes[0], states.length_m, 100.0),
                                      (axes[1], states.strain, 100.0),
                                      (axes[2], states.activation, 1.0)):
                v = values[:, rows] * scale
                mean = v.mean(axis=1)
                ax.plot(t, mean, style, color=colour, lw=1.2, label=label)
                if len(rows) > 1:
                    ax.fill_between(t, v.min(axis=1), v.max(axis=1), color=colour, alpha=0.12,
                                    lw=0)
    axes[0].set_ylabel("musculotendon length (cm)")
    axes[1].set_ylabel("length change vs rest (%)")
    axes[1].axhline(0.0, color="0.6", lw=0.6)
    axes[2].set_ylabel("activation")
    axes[2].set_ylim(-0.02, 1.02)
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
                   title="solid right, dashed left", title_fontsize=8)
    fig.suptitle(title or "Muscle lengths and activation")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=os.path.splitext(os.fspath(path))[1][1:].lower())
