"""Udacity's scoring of a rover's world map, shared by both sides.

The Udacity starter's ``create_output_images`` scores the world map it draws: **mapped** is the
share of the ground truth's navigable cells that the map marks navigable, **fidelity** the share
of the cells it marks navigable that are navigable in the ground truth, both in percent rounded
to 0.1; a sample is **located** when a rock cell of the map lies within 3 m of it. The project
requires **passing** as Udacity's rubric does (>= 40 % mapped at >= 60 % fidelity, at least one
rock located) and the **challenge** as every sample collected with the rover back within 3 m of
its start.

The autopilot scores its own map with these (``supporting_functions.map_statistics``); the
simulator's grader (``roversim.grade``) scores the map a solution draws in its inset. Frames and
units: maps are (H, W) arrays of 1 m cells indexed ``[y, x]``, positions in metres.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

#: A rock cell closer than this to a sample (m) locates it (the starter's ``< 3``).
LOCATED_WITHIN_M = 3.0
#: ... as a squared distance (m^2).
LOCATED_WITHIN_M2 = LOCATED_WITHIN_M ** 2

#: Udacity's pass rubric: at least this much mapped (%) ...
PASS_MAPPED_PERCENT = 40.0
#: ... at least at this fidelity (%) ...
PASS_FIDELITY_PERCENT = 60.0
#: ... and at least this many rocks located.
PASS_ROCKS_LOCATED = 1
#: The challenge: every sample collected and the rover within this distance (m) of its start.
HOME_WITHIN_M = 3.0


def mapped_and_fidelity(good: int, claimed: int, truth: int) -> tuple[float, float]:
    """(mapped %, fidelity %) from cell counts, as the starter computes them.

    ``good``: cells marked navigable that are navigable in the ground truth; ``claimed``: all
    cells marked navigable; ``truth``: the ground truth's navigable cells. Fidelity is 0 when
    nothing is marked (the starter's rule); mapped is 0 against an empty ground truth.
    """
    mapped = round(100.0 * int(good) / max(int(truth), 1), 1)
    fidelity = round(100.0 * int(good) / int(claimed), 1) if claimed else 0.0
    return mapped, fidelity


def score_cells(claimed: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(mapped %, fidelity %) of a boolean map of cells marked navigable against the ground
    truth's boolean navigable cells (same shape)."""
    claimed = np.asarray(claimed, dtype=bool)
    truth = np.asarray(truth, dtype=bool)
    good = np.count_nonzero(claimed & truth)
    return mapped_and_fidelity(good, np.count_nonzero(claimed), np.count_nonzero(truth))


def located_samples(rock: np.ndarray,
                    samples: Sequence[tuple[float, float]]) -> tuple[bool, ...]:
    """Per sample ``(x, y)`` (m): whether a rock cell of ``rock`` ((H, W) bool, ``[y, x]``)
    lies within ``LOCATED_WITHIN_M`` of it (strictly closer, as the starter)."""
    samples = list(samples)
    if not samples:
        return ()
    # np.nonzero of the 2-D mask, via the flat indices (much faster in NumPy 2).
    rock_y, rock_x = np.divmod(np.flatnonzero(rock), rock.shape[1])
    if not rock_x.size:
        return (False,) * len(samples)
    # Squared distance (m^2) from every sample to every rock cell.
    sx, sy = (np.array([p[i] for p in samples], dtype=float)[:, None] for i in (0, 1))
    d2 = (sx - rock_x) ** 2 + (sy - rock_y) ** 2
    return tuple(bool(v) for v in d2.min(axis=1) < LOCATED_WITHIN_M2)


def passes(mapped: float, fidelity: float, located: int) -> bool:
    """Udacity's pass rubric: >= 40 % mapped at >= 60 % fidelity and >= 1 rock located."""
    return (mapped >= PASS_MAPPED_PERCENT and fidelity >= PASS_FIDELITY_PERCENT
            and located >= PASS_ROCKS_LOCATED)


def challenge_met(collected: int, samples: int, distance_from_start: float) -> bool:
    """The challenge: every one of ``samples`` (> 0) collected and the rover within
    ``HOME_WITHIN_M`` of its start (``distance_from_start`` in m)."""
    return samples > 0 and collected >= samples and distance_from_start <= HOME_WITHIN_M
