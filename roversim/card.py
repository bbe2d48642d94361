"""The grade's report card (``card.png``): a picture of a grade a person would rather look at
than read ``grade.json``.

Left, the last map inset as the solution sent it; middle, the world's ground truth with the
cells the inset shows coloured right (navigable in both), wrong (shown navigable, not navigable)
and missed (navigable, not shown), the samples (filled when located) and the start; right,
mapped %, fidelity % and rocks over simulated time with the pass thresholds; below, the verdict
and the run's facts. Every figure on it comes from the grade (:func:`card_lines`), and the PNG
carries those lines in its ``Description`` text chunk, so a test can hold them against
``grade.json``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from formats import scoring

#: Cell colours of the middle panel (RGB 0..1).
RIGHT, WRONG, MISSED, ROCK, UNSEEN = (0.20, 0.62, 0.95), (0.90, 0.20, 0.20), (0.97, 0.78, 0.25), \
    (0.35, 0.35, 0.35), (0.08, 0.08, 0.08)


def verdict_text(grade: dict[str, Any]) -> tuple[str, str]:
    """("PASS at 254 s" / "FAIL" / "NOT GRADED", "challenge met at 512 s" / "challenge not met")."""
    v = grade["verdict"]
    if v["passed"]:
        head = f"PASS at {v['passed_at_s']:.0f} s"
    else:
        head = "NOT GRADED" if v["passed"] is None else "FAIL"
    challenge = f"met at {v['challenge_at_s']:.0f} s" if v["challenge"] else "not met"
    return head, "challenge " + challenge


def pace_text(grade: dict[str, Any]) -> str:
    """``"realtime x1"`` or ``"lockstep"``."""
    return grade["pace"] + (f" x{grade['speed']:g}" if grade["speed"] else "")


def card_lines(grade: dict[str, Any]) -> tuple[str, list[str]]:
    """(the verdict headline, the facts' lines), as the card prints them, from the grade alone."""
    m, v, rocks, drive = grade["map"], grade["verdict"], grade["rocks"], grade["drive"]
    verdict, challenge = verdict_text(grade)
    if v["passed"] is None:
        verdict += ": could not read the map inset"
    head = f"{verdict}  |  {challenge}"
    pace = pace_text(grade)
    if m["readable"]:
        figures = (f"mapped {m['mapped_percent']:.1f} %   fidelity {m['fidelity_percent']:.1f} %   "
                   f"rocks located {m['rocks_located']} of {rocks['samples']}   "
                   f"collected {rocks['collected']}")
    else:
        figures = f"{m['problem']}   collected {rocks['collected']} of {rocks['samples']}"
    first = v["first_met_s"]

    def when(key: str) -> str:
        return "never" if first[key] is None else f"{first[key]:.0f} s"

    lines = [
        figures,
        f"first met: {scoring.PASS_MAPPED_PERCENT:g} % mapped {when('mapped_40')}, "
        f"{scoring.PASS_FIDELITY_PERCENT:g} % fidelity {when('fidelity_60')}, a rock located "
        f"{when('located_1')}, all collected {when('all_collected')}",
        f"driven {drive['distance_driven_m']:.0f} m, stuck {drive['time_stuck_s']:.0f} s, "
        f"{drive['distance_from_start_m']:.1f} m from the start at the end",
        f"world {grade['world']}   seed {grade['seed']}   pace {pace}   "
        f"{grade['simulated_s']:.0f} of {grade['duration_s']:.0f} simulated s   "
        f"frames answered {grade['frames_answered']} of {grade['frames']}",
    ]
    if grade.get("failure"):
        lines.append(f"ended early: {grade['failure']['reason']}")
        lines += [f"    {line}" for line in (grade["failure"].get("last_traceback") or [])[-3:]]
    if grade.get("server"):
        lines.append(f"server: {grade['server']['command']}"
                     + ("  (legacy shim)" if grade.get("legacy_shim") else ""))
    return head, lines


def cell_classes(shown: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB of the ground truth's cells: right, wrong, missed, rock (not
    navigable, not shown), in the world frame ``[y, x]``."""
    image = np.empty((*truth.shape, 3))
    image[...] = ROCK
    image[truth] = MISSED
    image[shown & truth] = RIGHT
    image[shown & ~truth] = WRONG
    return image


def make_card(grade: dict[str, Any], truth: np.ndarray, inset_rgb: np.ndarray | None,
              reading: Any, path: Path) -> None:
    """Draw the card of ``grade`` into ``path`` (PNG). ``truth``: (H, W) bool ground truth;
    ``inset_rgb``: the last inset as received (None if there was none); ``reading``: its
    ``formats.inset.InsetReading`` (None when unreadable)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.patches import Patch

    head, lines = card_lines(grade)
    fig = plt.figure(figsize=(15, 7.6), dpi=100)
    grid = fig.add_gridspec(2, 3, height_ratios=[3.2, 1.15], width_ratios=[1, 1, 1.35],
                            left=0.03, right=0.97, top=0.93, bottom=0.02, hspace=0.12, wspace=0.12)
    colour = {True: "#1a7f37", False: "#b42318", None: "#8a6d00"}[grade["verdict"]["passed"]]
    fig.suptitle(head, fontsize=18, fontweight="bold", color=colour, x=0.03, ha="left")

    ax = fig.add_subplot(grid[0, 0])
    if inset_rgb is not None:
        ax.imshow(inset_rgb, interpolation="nearest")
    else:
        ax.text(0.5, 0.5, "no map inset", ha="center", va="center", transform=ax.transAxes)
    ax.set_title("the solution's map inset (as sent)", fontsize=11)
    ax.set_xticks([])
    ax.set_yticks([])

    ax = fig.add_subplot(grid[0, 1])
    height = truth.shape[0]
    extent = (0, truth.shape[1], 0, height)  # metres, y up
    if reading is not None:
        ax.imshow(cell_classes(reading.navigable, truth), origin="lower", extent=extent,
                  interpolation="nearest")
        m = grade["map"]
        ax.set_title(f"ground truth: {m['cells_shown_navigable']} cells shown navigable",
                     fontsize=11)
        ax.legend(handles=[Patch(color=RIGHT, label="right"), Patch(color=WRONG, label="wrong"),
                           Patch(color=MISSED, label="missed")],
                  loc="lower left", fontsize=8, framealpha=0.8)
    else:
        ax.imshow(np.where(truth[..., None], MISSED, UNSEEN), origin="lower", extent=extent)
        ax.set_title("ground truth (the inset could not be read)", fontsize=11)
    located = reading.located if reading is not None else (False,) * len(grade["samples"])
    for (x, y), found in zip(grade["samples"], located):
        ax.plot(x, y, "o", ms=7, mfc="white" if found else "none", mec="white", mew=1.5)
    sx, sy = grade["start"]
    ax.plot(sx, sy, "*", ms=12, color="#00d0d0", mec="black", mew=0.5)
    ax.set_xticks([])
    ax.set_yticks([])

    ax = fig.add_subplot(grid[0, 2])
    c = grade["curves"]
    t = np.asarray(c["t"], float)

    def series(key: str) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in c[key]], float)

    ax.plot(t, series("mapped_percent"), color="#1f77b4", label="mapped %")
    ax.plot(t, series("fidelity_percent"), color="#2ca02c", label="fidelity %")
    ax.axhline(scoring.PASS_MAPPED_PERCENT, color="#1f77b4", ls="--", lw=0.8)
    ax.axhline(scoring.PASS_FIDELITY_PERCENT, color="#2ca02c", ls="--", lw=0.8)
    ax.set_ylim(0, 102)
    ax.set_xlim(0, max(grade["duration_s"], 1.0))
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("%")
    rocks = ax.twinx()
    rocks.step(t, series("rocks_located"), where="post", color="#9467bd", label="rocks located")
    rocks.step(t, series("rocks_collected"), where="post", color="#ff7f0e",
               label="rocks collected")
    rocks.set_ylim(0, max(grade["rocks"]["samples"], 1) + 0.5)
    rocks.set_ylabel("rocks")
    if grade["verdict"]["passed_at_s"] is not None:
        ax.axvline(grade["verdict"]["passed_at_s"], color="#1a7f37", lw=1)
    handles = ax.get_legend_handles_labels()[0] + rocks.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.8)
    ax.set_title("over simulated time (dashed: the pass thresholds)", fontsize=11)

    ax = fig.add_subplot(grid[1, :])
    ax.axis("off")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=11.5, family="monospace",
            transform=ax.transAxes)
    fig.savefig(path, metadata={"Title": head, "Description": "\n".join(lines)})
    plt.close(fig)
