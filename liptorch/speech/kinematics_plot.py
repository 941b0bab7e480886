"""The Praat-style kinematics plot: the talker's lip aperture and liptorch's gap over time, above
the word and phone tiers (labelled boxes, bilabials shaded), closure spans marked."""
from __future__ import annotations

import os

import numpy as np

from ..io.outputs import atomic_path
from .kinematics import SEAL_GAP_MM, compare, contact_line_gap_mm
from .phonesets import visemes
from .transcripts import Transcript


def _tier(ax, items, name: str, shaded, xmax: float) -> None:
    from matplotlib.patches import Rectangle

    ax.set_xlim(0, xmax)
    ax.set_ylim(0, 1)
    ax.set_yticks([])
    ax.set_ylabel(name, rotation=0, ha="right", va="center", fontsize=8)
    for k, (start, end, label) in enumerate(items):
        ax.add_patch(Rectangle((start, 0), end - start, 1, fill=bool(shaded[k]), fc="#f4c7c3",
                               ec="#555555", lw=0.6))
        if label and end - start > 0.02:
            ax.text(0.5 * (start + end), 0.5, label, ha="center", va="center", fontsize=7,
                    clip_on=True)


def plot_kinematics(frames, token, transcript: Transcript, path: str | os.PathLike,
                    title: str | None = None) -> None:
    """Draw the plot of ``frames`` (a frames file) against ``token`` (an EMA token) on
    ``transcript`` into the PNG ``path`` (written atomically)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gap = contact_line_gap_mm(frames.lips, frames.lip, frames.section, frames.axis)
    ap = token.aperture_mm()
    report = compare(frames.time, gap, token.time, ap, transcript)
    classes = visemes(transcript)
    xmax = float(max(transcript.xmax, frames.time[-1], token.time[-1]))
    fig = plt.figure(figsize=(12, 5.2), dpi=110)
    grid = fig.add_gridspec(3, 1, height_ratios=[3.2, 0.55, 0.55], hspace=0.06)
    a1, a2, a3 = (fig.add_subplot(grid[i]) for i in range(3))
    for p, c in zip(transcript.phones, classes):
        a1.axvline(p.start_s, color="#dddddd", lw=0.6, zorder=0)
        if c == "bilabial":
            a1.axvspan(p.start_s, p.end_s, color="#f4c7c3", lw=0, zorder=0)
    a1.plot(token.time, ap, color="#1f4e9c", lw=1.5, label="talker |UL − LL| (left axis)")
    b1 = a1.twinx()
    b1.plot(frames.time, gap, color="#d07a00", lw=1.3, label="liptorch gap, middle third "
                                                              "(right axis)")
    b1.axhline(SEAL_GAP_MM, color="#b22222", lw=0.8, ls=":")
    for c in report["closures"]:
        if c["talker"] is not None:
            a1.plot(c["talker"], [np.min(ap)] * 2, "|-", color="#1f4e9c", ms=8, lw=2.5)
        if c["liptorch"] is not None:
            b1.plot(c["liptorch"], [0.0, 0.0], "|-", color="#d07a00", ms=8, lw=2.5)
    a1.set_xlim(0, xmax)
    a1.set_ylabel("talker aperture (mm)", color="#1f4e9c")
    b1.set_ylabel("liptorch gap (mm)", color="#d07a00")
    lo, hi = float(np.min(ap)), float(np.max(ap))
    a1.set_ylim(lo - 0.1 * (hi - lo), hi + 0.25 * (hi - lo))
    g_hi = float(max(np.max(gap), 1.0))
    b1.set_ylim(-0.1 * g_hi, 1.25 * g_hi)
    a1.tick_params(labelbottom=False)
    h1, l1 = a1.get_legend_handles_labels()
    h2, l2 = b1.get_legend_handles_labels()
    a1.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=7, frameon=False, ncol=2)
    a1.set_title(title or f"{token.sentence or token.source}: r = {report['aperture_r']:.2f}, "
                 f"range ×{report['range_ratio']:.2f}, fastest ×{report['fastest_ratio']:.2f}",
                 fontsize=10)
    words = [(s.start_s, s.end_s, s.label) for s in token.words]
    _tier(a2, words, "words", [False] * len(words), xmax)
    a2.tick_params(labelbottom=False)
    phones = [(p.start_s, p.end_s, p.label) for p in transcript.phones]
    _tier(a3, phones, "phones", [c == "bilabial" for c in classes], xmax)
    a3.set_xlabel("time (s)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


__all__ = ["plot_kinematics"]
