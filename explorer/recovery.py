"""Getting unstuck: detect missing progress from the pose, then escalate.

Detection (pose, not speed: a rover scraping along a wall or spinning its wheels may report
speed). Over a sliding window of ``window`` ticks during which the autopilot asked to move,
the rover is stuck when it covered less than ``min_progress`` m *and* turned less than
``min_turn`` degrees (an in-place turn is progress too).

Escalation, one step per detection, each a fixed manoeuvre of a number of ticks:

1. ``reverse``: back up with the wheels turned away from where it wanted to go
   (throttle < 0, steer = -sign(wanted) * 15; the simulator doubles the wheel angle in reverse);
2. ``turn``: turn in place (throttle 0, brake 0, full steer: 45 deg/s in the simulator) towards
   the side it wanted;
3. ``mark``: mark the cells just ahead of the rover as blocked for the planner, back up a little
   and replan (the autopilot does the marking and the replanning);
4. ``abandon``: as ``mark``, and the autopilot gives up its current goal (rock or frontier).

After ``abandon`` the ladder starts again, with the sides swapped on every other pass (a rover
wedged in a corner may only get out turning the other way). The level goes back to 0 once the
rover has made ``reset_progress`` m of progress from where it was first stuck.

Time is counted in ticks (distinct simulated frames), never the wall clock.
"""
from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from .control import Command

STEPS = ("reverse", "turn", "mark", "abandon")


@dataclasses.dataclass
class Manoeuvre:
    """A recovery action: its name, the command to hold and until which tick."""

    name: str
    command: Command
    until: int


class StuckDetector:
    """Missing progress over a window of ticks (units: m, degrees, ticks)."""

    #: ``update``'s shortcut: the newest pose's distance (``math.hypot``) must exceed
    #: ``min_progress`` by this factor, far more than the ulp by which NumPy's ``hypot`` of the
    #: window may differ from it
    CLEARLY = 1.0 + 1e-9

    def __init__(self, window: int = 75, min_progress: float = 0.3, min_turn: float = 12.0) -> None:
        self.window = window
        self.min_progress = min_progress
        self.min_turn = min_turn
        self._poses: collections.deque = collections.deque(maxlen=window)

    def reset(self) -> None:
        self._poses.clear()

    def update(self, pose: tuple[float, float, float], wants_motion: bool) -> bool:
        """Feed one tick's pose (x, y, yaw); returns True when stuck. Ticks where no motion was
        asked for (stopped on purpose, picking up) clear the window."""
        if not wants_motion:
            self._poses.clear()
            return False
        self._poses.append(pose)
        if len(self._poses) < self.window:
            return False
        x0, y0, yaw0 = self._poses[0]
        if math.hypot(pose[0] - x0, pose[1] - y0) >= self.min_progress * self.CLEARLY:
            return False  # the newest pose alone is progress enough: the window's maximum is more
        xs = np.array([p[0] for p in self._poses])
        ys = np.array([p[1] for p in self._poses])
        moved = float(np.max(np.hypot(xs - x0, ys - y0)))
        turned = abs((pose[2] - yaw0 + 180.0) % 360.0 - 180.0)
        return moved < self.min_progress and turned < self.min_turn


class Recovery:
    """The escalation ladder. ``start(tick, pose, wanted_steer)`` begins the next step;
    ``command(tick)`` gives the manoeuvre's command while it lasts (None when over)."""

    def __init__(self, fps: float = 30.0, reverse_s: float = 1.5, turn_s: float = 2.0,
                 reset_progress: float = 2.0) -> None:
        self.fps = fps
        self.reverse_ticks = int(round(reverse_s * fps))
        self.turn_ticks = int(round(turn_s * fps))
        self.reset_progress = reset_progress
        self.level = 0
        self.active: Manoeuvre | None = None
        self.stuck_at: tuple[float, float] | None = None
        self.count = 0  # detections so far
        self.cycle = 0  # passes through the ladder at this spot
        self.history: list[str] = []

    def start(self, tick: int, pose: tuple[float, float, float], wanted_steer: float) -> str:
        """Begin the next escalation step; returns its name."""
        if self.stuck_at is None:
            self.stuck_at = (pose[0], pose[1])
        name = STEPS[min(self.level, len(STEPS) - 1)]
        side = 1.0 if wanted_steer >= 0 else -1.0
        if self.cycle % 2:  # every other pass of the ladder tries the other side (a wedge)
            side = -side
        if name == "reverse":
            cmd, ticks = Command(-0.6, 0.0, -15.0 * side), self.reverse_ticks
        elif name == "turn":
            cmd, ticks = Command(0.0, 0.0, 15.0 * side, turning_in_place=True), self.turn_ticks
        else:  # mark / abandon: the autopilot marks and replans; back off meanwhile
            cmd, ticks = Command(-0.5, 0.0, 0.0), self.reverse_ticks // 2
        self.active = Manoeuvre(name, cmd, tick + ticks)
        self.level += 1
        self.count += 1
        self.history.append(name)
        return name

    def restart(self) -> None:
        """Back to the first step after a give-up, on the other side next time."""
        self.level = 0
        self.cycle += 1

    def command(self, tick: int) -> Command | None:
        """The active manoeuvre's command, or None when there is none (or it is over)."""
        if self.active is None:
            return None
        if tick >= self.active.until:
            self.active = None
            return None
        return self.active.command

    def progress(self, pose: tuple[float, float, float]) -> None:
        """Reset the ladder once the rover is ``reset_progress`` m from where it got stuck."""
        if self.stuck_at is not None and self.active is None and \
                math.hypot(pose[0] - self.stuck_at[0], pose[1] - self.stuck_at[1]) >= self.reset_progress:
            self.level = 0
            self.cycle = 0
            self.stuck_at = None


def cells_ahead(pose: tuple[float, float, float], near: float = 0.6, far: float = 1.6,
                half_width: float = 0.6) -> list[tuple[int, int]]:
    """World cells (x, y) covered by the box ``near..far`` m ahead of the rover, +/-
    ``half_width`` m sideways: what blocks it when it is stuck driving forward."""
    x, y, yaw = pose
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cells = set()
    for fx in np.arange(near, far + 1e-9, 0.25):
        for fy in np.arange(-half_width, half_width + 1e-9, 0.25):
            cells.add((int(x + c * fx - s * fy), int(y + s * fx + c * fy)))
    return sorted(cells)


def main() -> None:
    """Show the escalation on a rover that never moves."""
    detector, recovery = StuckDetector(window=30), Recovery()
    pose = (10.0, 10.0, 0.0)
    for tick in range(400):
        if recovery.command(tick) is None and detector.update(pose, True):
            print(f"tick {tick}: stuck -> {recovery.start(tick, pose, wanted_steer=5.0)}")
            detector.reset()


if __name__ == "__main__":
    main()
