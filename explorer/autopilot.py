"""The explorer autopilot: evidence-grid mapping, frontier exploration, sample collection,
recovery and the return home, as a state machine over simulated ticks.

Modes (``rover.mode``)::

    explore --rock seen--> approach --near_sample--> pickup --picked--> explore
       |  ^                   | (unreachable / timeout: rock abandoned) |
       |  +-------------------+                                          |
       +--no frontier left (and every sample in), time budget or home due--> home --within arrive m, stopped--> done

``recover`` interrupts any driving mode for one escalation step (``explorer.recovery``).

Clock. Telemetry carries no time and the headless simulator runs many times faster than real
time, so nothing here reads the wall clock for a decision. One *tick* is one simulated frame;
simulated seconds = ticks / ``fps``. The simulator sends every frame on up to 3 telemetry chains:
a telemetry whose frame and pose are those of the previous one is a repeat and gets the previous
answer again (no tick), except that a run of repeats as long as the chains per frame (learnt
from moving frames) is a new, identical frame (a rover standing still), see :class:`FrameClock`.
Frames it never saw (a simulator on the wall clock, as Unity, sends the newest frame when an
answer arrives, so a slow answer skips frames) are counted from the motion: a rover at speed
``v`` that moved ``d`` since the last frame it saw was away ``d * fps / v`` frames; turning in
place, the mean of that count over the recent moving frames stands in for it.

Ground truth is never used for a decision and neither are the telemetry's ``samples_x/_y``:
rocks come from the camera's rock mask; ``sample_count`` (samples remaining) tells how many are
left. The one use of ``samples_x/_y`` is bookkeeping after the fact: when a pickup ends, the
sample that vanished from the list names which of the rocks seen was collected (two rocks a few
metres apart are not confused by distance).
"""
from __future__ import annotations

import collections
import dataclasses
import logging
import math
import time
from typing import ClassVar

import numpy as np
from scipy import ndimage

from autopilots.base import RoverAutopilot

from .control import MAX_STEER, Command, PurePursuit, clamp, to_rover_frame
from .ground import wrap_degrees
from .mapping import EvidenceGrid, Rock
from .planning import (EIGHT, PathPlanner, cost_grid, frontier_cells, frontier_clusters, length_from,
                       line_of_sight, nearest_point)
from .recovery import Recovery, StuckDetector, cells_ahead

log = logging.getLogger(__name__)

#: m: a pocket's hidden sand this near a search goal beside it is what a look there is for
POCKET_NEAR = 4.0


class FrameClock:
    """Simulated ticks from telemetries that may repeat a frame 1..N times.

    ``update(is_new, frames)`` per telemetry returns True when a tick begins. A new frame
    advances the clock by ``frames`` (1, or more when frames were skipped; a fraction is carried
    over, and a new frame always advances it by at least 1). Repeats of a frame stand for more
    frames only past ``chains`` of them: a rover standing still sends identical frames, each on
    every chain (its repeats are answered at once, and the simulator, as Unity, sends at most one
    telemetry per chain per frame), so ``chains`` repeats are one more frame. ``chains`` starts
    as the given count (Unity's 3) and is the most telemetries any recent moving frame got (over
    the last ``history`` distinct frames, runs over twice the median left out: those are a rover
    standing still), never more than the count given: fewer chains show as shorter runs.
    """

    LEARN_AFTER = 10  # distinct frames seen before ``chains`` is re-estimated

    def __init__(self, chains: int = 3, history: int = 301) -> None:
        self.max_chains = max(1, int(chains))
        self.chains = self.max_chains
        self.tick = -1
        self._since = 0  # repeats since the last tick
        self._carry = 0.0  # fraction of a frame carried over from new frames
        self._run = 0  # telemetries of the current distinct frame
        self._runs: collections.deque = collections.deque(maxlen=history)
        self._run_counts: collections.Counter = collections.Counter()  # of the runs in _runs
        # ticks by where they came from: new frames, and repeats (the explorer's report)
        self.ticks_from = {"new": 0, "repeats": 0}

    def update(self, is_new: bool, frames: float = 1.0) -> bool:
        if is_new or self.tick < 0:
            if self._run:
                self._add_run(self._run)
                if len(self._runs) >= self.LEARN_AFTER:  # fewer chains: only on enough evidence
                    self.chains = max(1, min(self.max_chains, self._longest_usual_run()))
            self._run = 1
            self._since = 0
            if self.tick < 0:
                self.tick = 0
                return True
            self._carry += frames
            n = max(1, int(self._carry + 1e-9))
            self._carry = max(0.0, self._carry - n)
            self.tick += n
            self.ticks_from["new"] += n
            return True
        self._run += 1
        self._since += 1
        if self._since >= self.chains:
            self._since = 0
            self.tick += 1
            self.ticks_from["repeats"] += 1
            return True
        return False

    def _add_run(self, run: int) -> None:
        """Record a finished frame's telemetry count in the last ``history`` (and their counts)."""
        if len(self._runs) == self._runs.maxlen:
            oldest = self._runs[0]
            self._run_counts[oldest] -= 1
            if not self._run_counts[oldest]:
                del self._run_counts[oldest]
        self._runs.append(run)
        self._run_counts[run] += 1

    def _longest_usual_run(self) -> int:
        """The longest recent run at most twice their median (the upper median,
        ``sorted(runs)[len // 2]``), from the run counts: the runs are a few distinct values."""
        values = sorted(self._run_counts)
        rank, seen, median = len(self._runs) // 2, 0, values[-1]
        for value in values:
            seen += self._run_counts[value]
            if seen > rank:
                median = value
                break
        return max(v for v in values if v <= 2 * median)


@dataclasses.dataclass
class ExplorerAutopilot(RoverAutopilot):
    """Frontier-exploring, sample-collecting, home-returning autopilot (``--autopilot explorer``).

    Options (simulated seconds, metres): ``fps`` frames per simulated second (the clock);
    ``chains`` telemetries per frame expected at first; ``time_budget`` s after which it goes
    home whatever is left; ``home_by`` s by which it should be home (None, the default: no
    deadline; see "Home by a deadline"); ``replan_every`` ticks between replans; ``arrive`` m
    from the start that counts as home; ``approach_timeout`` s before a rock is given up for now (a rock seen
    is tried again, from another side, while time remains: at most ``rock_attempts`` times; a
    rock is approached from its first sighting, since one at the edge of the view is often in
    one frame only, but tried again only once seen twice);
    ``goal_timeout`` s without 1 m of progress along the path before a frontier is given up;
    ``look_angle`` deg (None, the default: off): a frontier reached with its unknown cells more
    than this off the nose is looked at (the rover turns in place towards them, for at most
    ``look_seconds`` s, until they are within ``look_done_angle``) before it is given up: the
    camera looks where the rover drives, so a side passage whose mouth the path ran along is
    otherwise marked explored unseen (off by default: measured faster on generated worlds but
    slower on Udacity's map, see the README);
    ``loose_for`` s of planning on the world map's looser rule once no frontier is reachable
    (and, nothing reachable on that rule either, for the rest of that time through the cells
    driven through too: the way the rover came is a way out).

    Glimpsed sand: while samples are missing, a cell with sand glimpsed (``EvidenceGrid.known``:
    a side passage seen past a bend) is known only once seen from within ``close_range`` m, so
    side passages are looked into on the way (a sample may lie there), and the wall feet are
    searched once no frontier is left, after the frontiers of sand glimpsed in the shadow of
    obstacles (``EvidenceGrid.known(shadows=True)``: a passage behind boulders) with
    ``stale_area`` m^2 unknown behind them, and after the pockets of sand glimpsed that no
    frame showed in plain view from close (``_pocket_cells``, ``pocket_depth`` cells deep at
    most, ``pocket_nav`` votes of sand: a notch between boulders at a wall foot, seen only
    past their faces), each looked into from beside it (the rover turns in place towards it
    on arrival, for at most ``look_seconds`` s). With every sample in, exploring goes in two
    rounds: the first takes every cell seen from within ``near_range`` m for known; when its
    frontiers run out, the second looks closer at glimpsed sand again, visiting only the
    frontiers that pay for their trip; when those run out too, the frontiers of sand glimpsed
    in the shadow of obstacles that pay (``shadow_last``: a narrow side passage whose mouth
    the faces of its near wall made look known). ``pays_first_round`` (off by default: faster,
    but it maps less, see the README's "Only frontiers that pay, from the first round"): the
    first round too visits only the frontiers that pay for their trip.

    Pockets on the way (``pocket_detour``, off by default): while samples are missing and
    frontiers remain, a pocket (as the search's) is looked into at once when a free cell beside
    it is within ``pocket_detour`` of path cost (the planner's: 1 a metre in the open, up to 13
    for a cell by a wall) and ``pocket_settled`` m or more from every frontier cell (ground
    still being explored shows pockets that a nearer look soon clears). A sample in a notch is
    then found when the rover passes by, not on a trip back once the map is done.
    ``pocket_view`` (off by default, see the README's "The search's budget and its looks"): a
    pocket is looked into from the reachable free cell that sees the most of its hidden sand
    ``pocket_view_range`` m away in a straight line, not from the cheapest cell beside it.

    Far sightings (with ``EvidenceGrid.far_range`` set; off by default, see the README's "Far
    sightings"): a sample glimpsed only past ``rock_range`` (its gold in the camera from 7-14
    m, never 3 pixels of it nearer: a sample in a notch seen through its mouth) is a far
    sighting; while samples are missing the rover drives to look at it from close
    (``_far_rock_trip``: within ``far_detour`` of path cost while frontiers remain, any
    reachable once none is left, at most ``far_attempts`` trips), and a rock there is then
    catalogued and collected as any other.

    Stopping rule: with every sample in, exploring stops once the map has grown by less than
    ``stale_gain`` for ``stale_after`` s and no frontier pays for its trip: a frontier pays
    when the unknown area behind it (``planning.unknown_behind``, within ``behind_radius`` m)
    is at least ``stale_area`` m^2 plus ``area_per_metre`` per metre of path to it.

    Home by a deadline (``home_by``, off by default): at every plan the trip home is estimated
    from the path to the start (``_estimate_home``) as ``home_eta`` = its length /
    ``home_speed`` + ``home_margin`` s. The rover goes home once ``sim_time + home_eta``
    reaches ``home_by``; while approaching a rock, once the rock's trip (its path's length /
    ``home_speed``) and a pickup (``pickup_seconds``) no longer fit in what is left before that
    (so a rock is not begun that would not be in the bed in time). ``time_budget`` still
    applies.
    """

    OPTIONS = ("fps", "time_budget", "home_by")  # from the command line (autopilots.registry)
    # A repeated telemetry (same frame and pose) never touches the map: its scores are kept.
    repeat_keeps_scores: ClassVar[bool] = True
    # Its decisions never read rover.samples_located (the map's rocks are its own).
    reads_samples_located: ClassVar[bool] = False

    fps: float = 30.0
    chains: int = 3
    time_budget: float = 750.0
    replan_every: int = 15
    arrive: float = 1.5
    home_radius: float = 3.0
    approach_timeout: float = 40.0
    goal_timeout: float = 40.0
    look_angle: float | None = None  # off; 40 looks (README: "Looking before giving a frontier up")
    look_done_angle: float = 20.0
    look_seconds: float = 4.0
    final_approach: float = 2.2
    unreachable_patience: int = 8
    loose_for: float = 30.0
    turn_weight: float = 30.0  # score per 180 deg of bearing to a frontier (10 before issue #16's tuning)
    keep_radius: float = 2.0  # m: a frontier this close to the goal is the goal's (hysteresis) ...
    keep_margin: float = 8.0  # ... and is kept unless its score is this much worse than the best
    shadow_last: bool = True  # with every sample in, shadowed sand that pays is explored last
    min_frontier: int = 3
    stale_after: float = 60.0
    stale_gain: float = 0.01
    pays_first_round: bool = False  # round 1 too only frontiers that pay (off: see the class)
    stale_area: int = 25
    area_per_metre: float = 0.1
    behind_radius: float = 10.0  # m; 6 m missed a region 6 m down a 2 m passage (generate(3301), seed 4)
    rock_attempts: int = 6
    search_seen: float = 50.0
    pocket_depth: int = 3
    pocket_nav: float = 10.0
    pocket_detour: float | None = None  # off (see "Pockets on the way")
    pocket_settled: float = 6.0
    pocket_view: bool = False  # off (README: "The search's budget and its looks")
    pocket_view_range: tuple[float, float] = (1.5, 4.0)  # m
    far_detour: float = 40.0  # path cost: a far sighting this cheap is looked at while exploring
    far_look: float = 6.0  # m: a far sighting seen from this near, within far_look_angle, is done
    far_look_angle: float = 30.0  # deg
    far_attempts: int = 2  # trips to a far sighting before it is given up
    rock_reach: float = 5.0
    home_by: float | None = None
    home_speed: float = 3.0
    home_margin: float = 6.0
    pickup_seconds: float = 10.0
    measure_work: bool = True

    def __post_init__(self) -> None:
        self.grid = EvidenceGrid()
        self.planner = PathPlanner()
        self.follower = PurePursuit()
        self.detector = StuckDetector(window=int(2.5 * self.fps))
        self.recovery = Recovery(fps=self.fps)
        self.clock = FrameClock(self.chains)
        self.blocked_until = np.full(self.grid.nav.shape, -1, np.int64)
        self.exhausted = np.zeros(self.grid.nav.shape, bool)
        self.mode = "explore"
        self.start_pose: tuple[float, float, float] | None = None
        self.path: np.ndarray | None = None
        self.goal: tuple[int, int] | None = None
        self.goal_since = 0  # tick of the last metre of progress towards the goal
        self.goal_moved_at = -10 ** 9  # tick of the last new goal (none before, or > 3 m away)
        # which part of the state machine gave the latest command (a report's figures only):
        # "follow" (the path), "look", "pocket look", "approach" (a rock's final metres),
        # "recovery", "pickup", "home" (arrived), "wait" (no path), "done"
        self.asked_by = ""
        # (yaw deg to face, tick to give up by, the frontier goal (x, y)) while looking at a
        # frontier reached (see the class), else None
        self.look: tuple[float, int, tuple[int, int]] | None = None
        self.looks = 0  # frontiers looked at
        self._known: np.ndarray | None = None  # the cells known at the last plan
        self._goal_left = math.inf  # m of path left at that progress
        self.target_rock: Rock | None = None
        self.approach_since = 0
        self.backoff_until = -1
        self.last_plan = -10 ** 9
        self.cmd = Command(0.0, 0.0, 0.0)
        self.pickup_sent_tick = -10 ** 9
        self.was_picking = False
        self.collected = 0
        self.frontiers_left = 0
        self.unreachable_plans = 0
        self.loose_until = -1  # tick until which plans use the looser map rule
        self.trail_until = -1  # tick until which plans pass through the cells driven through
        self.trail_plans = 0  # times that fallback was taken
        self.loose_plans = 0  # times that fallback was taken
        self.shadow_plans = 0  # plans that chose shadowed sand with every sample in (shadow_last)
        self.frontiers_exhausted = False
        self.close_looks_at: float | None = None  # s when the second round began (see the class)
        self.searching = False  # looking for missing samples along the wall feet
        self.searched = False  # a search was started at some point
        # (the search goal beside a pocket, the point (x, y) m to look at from there) while one
        # is searched (see _plan), else None
        self._pocket_look: tuple[tuple[int, int], tuple[float, float]] | None = None
        self.pocket_looks = 0  # pockets looked into
        self._far_target: Rock | None = None  # the far sighting driven to (_far_rock_trip)
        self.far_trips = 0  # trips to far sightings begun
        self._gain_ref: tuple[int, int] | None = None  # (tick, navigable cells) of the last gain
        self.go_home_reason: str | None = None
        self.went_home_at: float | None = None  # s
        self.home_path_m: float | None = None  # m, behind home_eta (the latest estimate)
        self._home_cell: tuple[int, int] | None = None  # (x, y) the path home ends at
        # cells the rover's position has been in (bool [y, x]): passable in fact, whatever the
        # map says; the way home plans through them once the map alone has none (see _plan)
        self.trail = np.zeros((self.grid.size, self.grid.size), bool)
        self.home_on_trail = False
        self._home_bound = False  # home_path_m is the path's cost, not its length
        self.home_path_m_at_leaving: float | None = None
        self._rock_eta = 0.0  # s to the rock approached, from the latest plan
        self.completed_at: float | None = None
        self.stuck_ticks = 0
        self.recoveries = 0
        self.plans = 0
        self.work_ms: list[float] = []  # wall-clock ms of drive() per telemetry
        self.work_cpu_ms: list[float] = []  # CPU ms of drive() per telemetry (load-independent)
        self._prev_frame = None
        self._prev_pose = None
        self._grid_costs = None
        self._left_memo: tuple | None = None  # (path, i, its length from point i), _path_left
        self._skips: collections.deque = collections.deque(maxlen=31)  # recent frames-since counts
        self._samples_seen: list[tuple[float, float]] | None = None  # the telemetry's list
        self._samples_at_pickup: list[tuple[float, float]] | None = None

    # ------------------------------------------------------------------ API
    @property
    def sim_time(self) -> float:
        """Simulated seconds since the first telemetry (ticks / fps)."""
        return max(self.clock.tick, 0) / self.fps

    @property
    def completed(self) -> bool:
        """True once the mission is over: home reached (within ``home_radius`` m, stopped) after
        every sample was collected and the frontiers ran out, or after the time budget."""
        return self.completed_at is not None

    @property
    def home_eta(self) -> float | None:
        """The latest estimate of the trip home, s (see "Home by a deadline"), or None."""
        return self.trip_seconds(self.home_path_m)

    def trip_seconds(self, path_m: float | None) -> float | None:
        """The trip home's estimate (s) for a path of ``path_m`` m: ``path_m / home_speed +
        home_margin`` (None for None)."""
        return None if path_m is None else path_m / self.home_speed + self.home_margin

    def distance_to_start(self) -> float | None:
        if self.start_pose is None or self.rover.pos is None:
            return None
        return math.hypot(self.rover.pos[0] - self.start_pose[0], self.rover.pos[1] - self.start_pose[1])

    def view_overlay(self) -> dict:
        """The current plan for the live view: ``path`` [[x, y], ...] (m, world frame, at most
        200 points) and ``target`` [x, y] (the frontier goal, the rock approached or home)."""
        path = None
        if self.path is not None and len(self.path):
            step = max(1, len(self.path) // 200)
            path = [[round(float(x), 2), round(float(y), 2)] for x, y in self.path[::step]]
        target = None
        if self.mode == "approach" and self.target_rock is not None:
            target = [round(float(self.target_rock.x), 2), round(float(self.target_rock.y), 2)]
        elif self.mode in ("home", "done") and self.start_pose is not None:
            target = [round(float(self.start_pose[0]), 2), round(float(self.start_pose[1]), 2)]
        elif self.goal is not None:
            target = [self.goal[0] + 0.5, self.goal[1] + 0.5]
        return {"path": path, "target": target, "mode": self.mode}

    def summary(self) -> dict:
        out = super().summary()
        d = self.distance_to_start()
        work = np.asarray(self.work_ms) if self.work_ms else np.zeros(1)
        cpu = np.asarray(self.work_cpu_ms) if self.work_cpu_ms else np.zeros(1)
        eta_at_leaving = self.trip_seconds(self.home_path_m_at_leaving)
        out.update({
            "autopilot": "explorer",
            "completed": self.completed,
            "completed_at": None if self.completed_at is None else round(self.completed_at, 2),
            "returned_home": bool(self.completed and d is not None and d <= self.home_radius),
            "distance_to_start": None if d is None else round(d, 2),
            "sim_time": round(self.sim_time, 2),
            "go_home_reason": self.go_home_reason,
            "went_home_at": None if self.went_home_at is None else round(self.went_home_at, 2),
            "home_eta_at_leaving": None if eta_at_leaving is None else round(eta_at_leaving, 2),
            "home_path_m_at_leaving": None if self.home_path_m_at_leaving is None
            else round(self.home_path_m_at_leaving, 2),
            "searched": self.searched,
            "pocket_looks": self.pocket_looks,
            "far_sightings": len(self.grid.far_rocks.rocks),
            "far_trips": self.far_trips,
            "close_looks_at": None if self.close_looks_at is None else round(self.close_looks_at, 2),
            "rocks_seen": len(self.grid.rocks.rocks),
            "rocks_abandoned": sum(r.state == "abandoned" for r in self.grid.rocks.rocks),
            "recoveries": self.recoveries,
            "loose_plans": self.loose_plans,
            "home_on_trail": self.home_on_trail,
            "trail_plans": self.trail_plans,
            "shadow_plans": self.shadow_plans,
            "frontier_looks": self.looks,
            "recovery_steps": dict(collections.Counter(self.recovery.history)),
            "plans": self.plans,
            "frames_mapped": self.grid.frames_used,
            "clock_ticks": dict(self.clock.ticks_from, chains=self.clock.chains,
                                skip_mean=round(self._skip_mean(), 3)),
            "frames_not_level": self.grid.frames_rejected,
            "work_ms_median": round(float(np.median(work)), 3),
            "work_ms_p99": round(float(np.percentile(work, 99)), 3),
            "work_cpu_ms_median": round(float(np.median(cpu)), 3),
            "work_cpu_ms_p99": round(float(np.percentile(cpu, 99)), 3),
        })
        return out

    # ------------------------------------------------------------------ one telemetry
    def drive(self, telemetry, frame) -> None:
        if not self.measure_work:
            self._drive(frame, telemetry)
            return
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            self._drive(frame, telemetry)
        finally:  # measurement only: no decision reads these clocks
            self.work_ms.append((time.perf_counter() - t0) * 1e3)
            self.work_cpu_ms.append((time.thread_time() - c0) * 1e3)

    def _drive(self, frame, telemetry=None) -> None:
        rover = self.rover
        if telemetry is not None:
            xs, ys = getattr(telemetry, "samples_x", None), getattr(telemetry, "samples_y", None)
            if xs is not None and ys is not None:
                self._samples_seen = list(zip(map(float, xs), map(float, ys)))
        pose = (float(rover.pos[0]), float(rover.pos[1]), float(rover.yaw))
        new_frame = frame is not self._prev_frame or pose != self._prev_pose
        if not self.clock.update(new_frame, self._frames_since(pose) if new_frame else 1):
            self._emit(self.cmd, pickup=False)  # a repeat of the frame just answered
            return
        tick = self.clock.tick
        if self.start_pose is None:
            self.start_pose = pose
        cx, cy = int(pose[0]), int(pose[1])
        if 0 <= cy < self.trail.shape[0] and 0 <= cx < self.trail.shape[1]:
            self.trail[cy, cx] = True
        if new_frame:
            _, nav, obstacles, rock = frame.segmentation
            if self.insets:  # the vision inset (obstacles red, rock green, navigable blue)
                vision = getattr(frame.segmentation, "vision_image", None)
                if vision is not None:
                    np.copyto(rover.vision_image, vision)
                else:
                    rover.vision_image[:, :, 0] = obstacles * 255
                    rover.vision_image[:, :, 1] = rock * 255
                    rover.vision_image[:, :, 2] = nav * 255
            self.grid.update(rover.pos, rover.yaw, rover.pitch, rover.roll, nav, obstacles, rock, tick)
            self.grid.write_worldmap(rover.worldmap)
        self._prev_frame, self._prev_pose = frame, pose
        cmd, pickup = self._decide(tick, pose)
        self.cmd = cmd
        rover.mode = self.mode
        self._emit(cmd, pickup)

    #: the motion-based count of skipped frames: only at ``SKIP_MIN_SPEED`` m/s or more, only
    #: from ``SKIP_MIN_RATIO`` frames' worth of motion (in lock-step, 1 frame's worth), at most
    #: ``SKIP_MAX`` frames at once
    SKIP_MIN_SPEED = 0.5
    SKIP_MIN_RATIO = 1.6
    SKIP_MAX = 15

    def _frames_since(self, pose: tuple[float, float, float]) -> float:
        """Frames since the last one seen, for a new frame: from the motion when moving (1
        unless the rover, at a steady speed, covered clearly more than a frame's distance),
        else (turning in place) the mean of the recent moving counts."""
        prev = self._prev_pose
        v = abs(float(self.rover.vel or 0.0))
        if prev is not None and v >= self.SKIP_MIN_SPEED:
            ratio = math.hypot(pose[0] - prev[0], pose[1] - prev[1]) * self.fps / v
            frames = min(int(round(ratio)), self.SKIP_MAX) if ratio >= self.SKIP_MIN_RATIO else 1
            self._skips.append(frames)
            return frames
        return self._skip_mean()

    def _skip_mean(self) -> float:
        """The mean of the recent moving frames-since counts (1 before any)."""
        return sum(self._skips) / len(self._skips) if self._skips else 1.0

    def _emit(self, cmd: Command, pickup: bool) -> None:
        rover = self.rover
        rover.throttle = float(cmd.throttle)
        rover.brake = float(cmd.brake)
        rover.steer = clamp(float(cmd.steer), -MAX_STEER, MAX_STEER)
        rover.send_pickup = bool(pickup)

    # ------------------------------------------------------------------ the state machine
    def _decide(self, tick: int, pose: tuple[float, float, float]) -> tuple[Command, bool]:
        rover = self.rover
        speed = float(rover.vel or 0.0)
        stop = Command(0.0, 2.0, 0.0)

        # Picking up: wait; when it ends the nearest rock is in the bed.
        if rover.picking_up:
            if not self.was_picking:
                self._samples_at_pickup = self._samples_seen
            self.was_picking = True
            self.mode = "pickup"
            self.detector.reset()
            self.asked_by = "pickup"
            return Command(0.0, 0.0, 0.0), False
        if self.was_picking:
            self.was_picking = False
            self._picked_up(pose)
        if self.mode == "done":
            self.asked_by = "done"
            return stop, False

        # A sample within reach: stop and pick it up (whatever the mode).
        if rover.near_sample:
            self.detector.reset()
            self.mode = "pickup"
            self.asked_by = "pickup"
            if abs(speed) < 0.05 and tick - self.pickup_sent_tick > 3:
                self.pickup_sent_tick = tick
                return stop, True
            return stop, False
        if self.mode == "pickup":  # near_sample went away before the pickup: approach again
            self.mode = "approach" if self.target_rock is not None else "explore"

        if self.mode != "home" and self.sim_time >= self.time_budget:
            self._go_home("time budget")
        elif self._home_due():
            self._go_home(f"home due by {self.home_by:.0f} s (trip home ~{self.home_eta:.0f} s)")

        # Recovery manoeuvre in progress, or a new one if stuck.
        self.recovery.progress(pose)
        manoeuvre = self.recovery.command(tick)
        if manoeuvre is not None:
            self.asked_by = "recovery"
            return manoeuvre, False
        if self.detector.update(pose, self._wants_motion()):
            self.detector.reset()
            self.stuck_ticks += self.detector.window
            self.asked_by = "recovery"
            return self._stuck(tick, pose), False

        if self.mode == "approach":
            cmd = self._approach(tick, pose, speed)
            if cmd is not None:
                self.asked_by = "approach"
                return cmd, False
        if tick - self.last_plan >= (self.replan_every if self.path is not None else 6):
            self._plan(tick, pose)
        if self.mode == "home" and self.start_pose is not None:
            d = math.hypot(pose[0] - self.start_pose[0], pose[1] - self.start_pose[1])
            if d <= self.arrive or (self.path is None and d <= self.home_radius):
                if abs(speed) < 0.05 and d <= self.home_radius:
                    self.mode = "done"
                    self.completed_at = self.sim_time
                    log.info("%s: home at %.1f s, %.2f m from the start", self.name, self.sim_time, d)
                self.asked_by = "home"
                return stop, False
        if self.look is not None:
            self.asked_by = "pocket look" if self._looking_into_pocket() else "look"
            cmd = self._look(tick, pose, speed)
            if cmd is not None:
                return cmd, False
        self.asked_by = "follow"
        if self.path is None:
            if self.mode == "home":
                return self._home_direct(pose, speed), False
            self.asked_by = "wait"
            if tick < self.backoff_until:
                return Command(-0.4, 0.0, 0.0), False
            return stop, False
        if self.mode == "explore" and self.goal is not None:
            gx, gy = self.goal[0] + 0.5, self.goal[1] + 0.5
            left = self._path_left(pose)
            if left < self._goal_left - 1.0:  # a metre of progress: the timeout starts again
                self._goal_left, self.goal_since = left, tick
            reached = math.hypot(pose[0] - gx, pose[1] - gy) <= 1.5
            if reached or tick - self.goal_since > self.goal_timeout * self.fps:
                yaw = self._pocket_yaw(self.goal, pose) if reached else None
                if yaw is not None:  # a pocket beside the search goal: look into it
                    self.pocket_looks += 1
                elif reached:
                    yaw = self._look_yaw(self.goal, pose)
                    self.looks += yaw is not None
                if yaw is not None:
                    self.look = (yaw, tick + int(self.look_seconds * self.fps), self.goal)
                    self.asked_by = "pocket look" if self._looking_into_pocket() else "look"
                    self.path = None
                    return Command(0.0, 1.5, 0.0, True), False
                self._leave_goal(self.goal)
                self.asked_by = "wait"
                return Command(0.0, 0.5, 0.0), False
        clearance = self._clearance(pose)
        cmd = self.follower.command(pose, speed, self.path, clearance,
                                    stop_at_end=self.mode in ("home", "approach"))
        return cmd, False

    def _home_due(self) -> bool:
        """Whether the trip home (``home_eta``) no longer leaves time for what the rover is
        doing: exploring, or a rock's trip and pickup while approaching (see the class)."""
        if self.home_by is None or self.home_eta is None or \
                self.mode not in ("explore", "approach"):
            return False
        if self._home_spare() <= 0.0 and self._home_bound:
            # Due by the bound from an earlier plan (the rover was busy since: a recovery, the
            # last metres to a rock): trace that plan's path home before deciding.
            self._trace_home()
        return self._home_spare() <= 0.0

    def _home_spare(self) -> float:
        """Seconds left once the trip home (and, approaching, the rock first) is counted."""
        spare = self.home_by - self.sim_time - self.home_eta
        if self.mode == "approach":
            spare -= self._rock_eta + self.pickup_seconds
        return spare

    def _estimate_home(self, costs: np.ndarray, grid) -> None:
        """``home_eta`` (s) for this plan's ``costs``: the path home's length / ``home_speed``
        + ``home_margin``. The path goes to the start's cell, else to the cheapest reachable free
        cell within 3 m of it; with neither, the straight line times 1.5 stands in for it. The
        path is traced only when home may be due: its cost (weighted metres, never less than
        its length) bounds the estimate from above (``_home_bound``), and while that bound
        leaves time the bound is the estimate."""
        sx, sy = self.start_pose[0], self.start_pose[1]
        cell = (int(sx), int(sy))
        cost = float(costs[cell[1], cell[0]])
        if not math.isfinite(cost):
            cell = self.planner.best_cell_near(sx, sy, 3.0, grid.free)
            cost = self.planner.cost_to(cell) if cell is not None else math.inf
        self._home_cell, self._home_bound = cell, False
        if not math.isfinite(cost):
            pos = self.rover.pos
            self.home_path_m = 1.5 * math.hypot(float(pos[0]) - sx, float(pos[1]) - sy)
            return
        self.home_path_m, self._home_bound = cost, True
        if self._home_spare() <= 0.0:
            self._trace_home()

    def _trace_home(self) -> None:
        """``home_path_m`` (so ``home_eta``) from the length of the last plan's path home."""
        path = self.planner.path_to(self._home_cell)
        if path is not None:
            self.home_path_m, self._home_bound = length_from(path, 0), False

    def _path_left(self, pose) -> float:
        """``planning.path_left(self.path, pose)`` (m), the length from the nearest point
        computed once per (path, nearest point): the rover passes a point every few frames."""
        if self.path is None or len(self.path) == 0:
            return math.inf
        i = nearest_point(self.path, pose)
        memo = self._left_memo
        if memo is None or memo[0] is not self.path or memo[1] != i:
            memo = self._left_memo = (self.path, i, length_from(self.path, i))
        return memo[2]

    def _look_yaw(self, goal: tuple[int, int], pose) -> float | None:
        """The yaw (deg) to face to look at the unknown cells of the frontier at ``goal`` (x, y)
        just reached: towards the unknown cells next to its frontier cells within 2.5 m (those
        about to be marked explored), when they lie more than ``look_angle`` off the nose;
        None when they do not (or there are fewer than 3), when looks are off (``look_angle``
        None), or when a look of ``look_seconds`` would no longer fit before ``home_by`` with
        the trip home."""
        known = self._known
        if self.look_angle is None or known is None or self._grid_costs is None:
            return None
        eta = self.home_eta
        if self.home_by is not None and eta is not None and \
                self.sim_time + eta + self.look_seconds >= self.home_by:
            return None  # no time for it before the deadline (see "Home by a deadline")
        x, y = goal
        w = (slice(max(y - 4, 0), y + 5), slice(max(x - 4, 0), x + 5))
        unknown = ~known[w]
        yy, xx = np.mgrid[w][:, :unknown.shape[0], :unknown.shape[1]]
        fronts = frontier_cells(self._grid_costs.free, known, w)[w] & \
            (np.hypot(xx - x, yy - y) <= 2.5) & ~self.exhausted[w]
        beyond = unknown & ndimage.binary_dilation(fronts, structure=EIGHT)
        if np.count_nonzero(beyond) < 3:
            return None
        ux, uy = float(xx[beyond].mean()) + 0.5, float(yy[beyond].mean()) + 0.5
        yaw = math.degrees(math.atan2(uy - pose[1], ux - pose[0]))
        return yaw if abs(wrap_degrees(yaw - pose[2])) > self.look_angle else None

    def _look(self, tick: int, pose, speed: float) -> Command | None:
        """The command while looking at a frontier reached (``self.look``), or None once done
        (facing it, out of time, or no longer exploring): then the frontier is given up."""
        yaw, until, goal = self.look
        off = wrap_degrees(yaw - pose[2])
        if self.mode == "explore" and abs(off) > self.look_done_angle and tick < until:
            if abs(speed) > 0.3:
                return Command(0.0, 1.5, 0.0, True)
            return Command(0.0, 0.0, math.copysign(MAX_STEER, off), True)
        self.look = None
        if self.mode == "explore":
            self._leave_goal(goal)
        return None

    def _leave_goal(self, goal: tuple[int, int]) -> None:
        """Done with ``goal`` (x, y), reached or given up: the cells within 2.5 m are marked
        explored (unless it ended a far sighting's trip, ``_far_trip_over``) and the next
        tick plans again."""
        if not self._far_trip_over(goal):
            self._exhaust(goal, 2.5)
        self.goal, self.path = None, None
        self.last_plan = -10 ** 9

    def _wants_motion(self) -> bool:
        c = self.cmd
        return self.mode in ("explore", "approach", "home") and (c.throttle != 0.0 or c.turning_in_place)

    def _clearance(self, pose) -> float:
        if self._grid_costs is None:
            return 3.0
        x, y = int(pose[0]), int(pose[1])
        if 0 <= y < self._grid_costs.clearance.shape[0] and 0 <= x < self._grid_costs.clearance.shape[1]:
            return float(self._grid_costs.clearance[y, x])
        return 1.0

    # ------------------------------------------------------------------ events
    def _vanished_sample(self) -> tuple[float, float] | None:
        """The sample that left the telemetry's list during the pickup just ended, if exactly
        one did (else None: no list, or the list did not change)."""
        before, after = self._samples_at_pickup, self._samples_seen
        if not before or after is None or len(after) != len(before) - 1:
            return None
        gone = [p for p in before if min((math.hypot(p[0] - q[0], p[1] - q[1]) for q in after),
                                         default=math.inf) > 0.05]
        return gone[0] if len(gone) == 1 else None

    def _picked_up(self, pose) -> None:
        """A pickup ended: mark the rock collected, with its duplicate sightings.

        When the telemetry's sample list says which sample vanished, the sightings nearer to it
        than to any sample still listed are that rock; otherwise (no list) the nearest rock
        within 3 m of the rover and the sightings within 3 m of it."""
        before, gone = self._samples_at_pickup, self._vanished_sample()
        self._samples_at_pickup = None
        if gone is not None:
            left = [p for p in before if p != gone]
            for rock in self.grid.rocks.rocks:
                if rock.state == "collected":
                    continue
                d = rock.distance(*gone)
                if d < 3.0 and all(d < rock.distance(*p) for p in left):
                    rock.state = "collected"
        else:
            rock = self.grid.rocks.nearest(pose[0], pose[1], ("pending", "abandoned"))
            if rock is not None and rock.distance(pose[0], pose[1]) < 3.0:
                rock.state = "collected"
                for other in self.grid.rocks.rocks:  # duplicate sightings of the same rock
                    if other.state != "collected" and other.distance(rock.x, rock.y) < 3.0:
                        other.state = "collected"
        self.collected += 1
        self.target_rock = None
        self.mode = "explore"
        self.path = None
        self.last_plan = -10 ** 9

    def _go_home(self, reason: str) -> None:
        if self.mode in ("home", "done"):
            return
        log.info("%s: going home at %.1f s (%s)", self.name, self.sim_time, reason)
        self.mode = "home"
        self.go_home_reason = reason
        self.went_home_at = self.sim_time
        if self._home_bound:  # the length, for the report (the bound was enough till now)
            self._trace_home()
        self.home_path_m_at_leaving = self.home_path_m
        self.target_rock = None
        self.path = None
        self.last_plan = -10 ** 9

    def _exhaust(self, cell: tuple[int, int], radius: float) -> None:
        x, y = cell
        r = int(math.ceil(radius))
        yy, xx = np.mgrid[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1]
        inside = np.hypot(xx - x, yy - y) <= radius
        yy, xx = yy[inside], xx[inside]
        ok = (yy < self.exhausted.shape[0]) & (xx < self.exhausted.shape[1])
        self.exhausted[yy[ok], xx[ok]] = True

    def _abandon_rock(self, why: str) -> None:
        rock = self.target_rock
        if rock is not None:
            rock.state = "abandoned"
            rock.attempts += 1
            if rock.cell is not None:
                rock.approaches.append(rock.cell)
            log.info("%s: abandoning the rock at (%.1f, %.1f): %s", self.name, rock.x, rock.y, why)
        self.target_rock = None
        self.mode = "explore"
        self.path = None
        self.last_plan = -10 ** 9

    def _stuck(self, tick: int, pose) -> Command:
        self.recoveries += 1
        step = self.recovery.start(tick, pose, self.cmd.steer)
        log.info("%s: stuck at (%.1f, %.1f) in %s: %s", self.name, pose[0], pose[1], self.mode, step)
        if step in ("mark", "abandon"):
            expiry = tick + int(90 * self.fps)
            own = (int(pose[0]), int(pose[1]))
            for x, y in cells_ahead(pose):
                if (x, y) != own and 0 <= y < self.blocked_until.shape[0] and \
                        0 <= x < self.blocked_until.shape[1]:
                    self.blocked_until[y, x] = expiry
            self.path = None
            self.last_plan = -10 ** 9
        if step == "abandon":
            if self.mode == "approach":
                self._abandon_rock("stuck")
            elif self.mode == "explore" and self.goal is not None:
                self._exhaust(self.goal, 3.0)
            self.recovery.restart()  # the ladder again after giving up, other side next
        return self.recovery.command(tick) or Command()

    # ------------------------------------------------------------------ planning
    def _plan(self, tick: int, pose) -> None:
        self.last_plan = tick
        self.plans += 1
        rx, ry = int(pose[0]), int(pose[1])
        blocked = self.blocked_until > tick
        loose = tick < self.loose_until  # see the fallback below: no frontier reachable
        navigable = (self.grid.navigable_loose if loose else self.grid.navigable).copy()
        if (self.home_on_trail and self.mode == "home") or tick < self.trail_until:
            navigable |= self.trail
        # The rover's own cell and its neighbours (under and beside it, never in the camera's
        # view) are passable unless decided obstacle.
        y0, y1, x0, x1 = max(ry - 1, 0), ry + 2, max(rx - 1, 0), rx + 2
        navigable[y0:y1, x0:x1] |= ~self.grid.obstacle[y0:y1, x0:x1]
        grid = cost_grid(navigable, blocked, force_free=(rx, ry))
        costs = self.planner.plan(grid, (rx, ry))
        if np.count_nonzero(np.isfinite(costs)) < 10:
            # Walled in on the map (the rover cut a corner onto cells decided obstacle): where
            # it stands is passable in fact, so free the cells around it.
            y0, y1, x0, x1 = max(ry - 2, 0), ry + 3, max(rx - 2, 0), rx + 3
            navigable[y0:y1, x0:x1] = True
            grid = cost_grid(navigable, blocked, force_free=(rx, ry))
            costs = self.planner.plan(grid, (rx, ry))
        self._grid_costs = grid
        if self.start_pose is not None and self.home_by is not None:
            self._estimate_home(costs, grid)

        if self.mode == "home":
            sx, sy = int(self.start_pose[0]), int(self.start_pose[1])
            goal = (sx, sy) if np.isfinite(costs[sy, sx]) else \
                self.planner.best_cell_near(self.start_pose[0], self.start_pose[1], 3.0, grid.free)
            if goal is None and blocked.any():
                # No way home: the cells marked blocked while getting unstuck may seal it off.
                self.blocked_until[:] = -1
                self._plan(tick, pose)
                return
            if goal is None and not self.home_on_trail:
                # Still none: the rover is where the map has no way out (a rock's nook reached
                # straight past cells decided obstacle, generate(6120), seed 1). The way it came
                # is a way back: plan home through the cells it has driven through too.
                log.info("%s: no way home on the map at %.1f s: planning through the cells "
                         "driven through", self.name, self.sim_time)
                self.home_on_trail = True
                self._plan(tick, pose)
                return
            if goal is None:  # as close to the start as the map allows, then straight on
                goal = self._reachable_cell_nearest(costs, self.start_pose[:2], (rx, ry))
            self._set_path(goal, tick)
            if self.path is not None:  # end exactly at the start point
                self.path = np.vstack([self.path, [self.start_pose[:2]]])
            return

        # Rocks first: the cheapest pending one that can be reached.
        if self.mode in ("explore", "approach"):
            best, best_cost, best_cell = None, math.inf, None
            for rock in self.grid.rocks.pending(min_sightings=1):
                # The nearest reachable free cell, within 2.5 m, else within rock_reach m with a
                # clear line to the rock (a rock in a nook: the path ends straight at it), else,
                # once only the search is left, any within rock_reach m.
                cell = self._rock_cell(rock, grid, blocked)
                if cell is None:
                    continue
                c = self.planner.cost_to(cell)
                if c < best_cost:
                    best, best_cost, best_cell = rock, c, cell
            if best is not None:
                if best is not self.target_rock:
                    self.target_rock = best
                    self.approach_since = tick
                best.cell = best_cell
                self.mode = "approach"
                self._set_path(best_cell, tick)
                if self.path is not None:
                    self.path = np.vstack([self.path, [[best.x, best.y]]])
                    self._rock_eta = length_from(self.path, 0) / self.home_speed
                return
            if self.mode == "approach":  # the rock became unreachable
                if self.target_rock is not None and \
                        self.target_rock.distance(pose[0], pose[1]) > self.final_approach:
                    self._abandon_rock("no path")
                self.mode = "explore"

        closer = self.close_looks_at is not None  # the second round, every sample in
        known = self._known = self.grid.known(glimpse=closer or self.rover.sample_count > 0)
        cells, fronts = self.frontiers(grid, costs, known, pose)
        shadow = None  # the frontiers of shadowed sand that pay (_shadow_paying), once asked for
        stale = self._exploring_stale(tick, fronts)
        if stale:
            shadow = self._shadow_paying(closer, grid, costs, pose)
        if stale and not shadow:
            if self._look_closer(tick, pose):
                return
            self.frontiers_exhausted = True
            self._go_home(f"all samples collected, map unchanged for {self.stale_after:.0f} s")
            self._plan(tick, pose)
            return
        self.frontiers_left = len(fronts)
        if not fronts and self._has_frontier(cells, grid.window) and self.unreachable_plans < self.unreachable_patience:
            # Frontiers exist but none is reachable from here: often a tight spot (against a
            # wall, beside a rock); back off a little and try again before concluding.
            self.unreachable_plans += 1
            self.path = None
            self.backoff_until = tick + int(0.7 * self.fps)
            return
        if not fronts and tick >= self.loose_until and self._has_frontier(cells, grid.window):
            # Still none reachable: the rover's part of the map is cut off from the rest. Either
            # cells marked blocked while getting unstuck seal a narrow corridor, or a passage it
            # drove through lost its navigable majority (frames from a pitched body, dark sand at
            # the wall feet). For ``loose_for`` s, plan on the map's looser rule (navigable at
            # ``EvidenceGrid.map_ratio``, the one the world map shows) with no cell blocked;
            # still nothing reachable then, and the frontiers are truly out of reach.
            log.info("%s: no frontier reachable at %.1f s: planning on the looser map rule with "
                     "%d blocked cell(s) freed", self.name, self.sim_time, int(np.count_nonzero(blocked)))
            self.blocked_until[:] = -1
            self.loose_until = tick + int(self.loose_for * self.fps)
            self.loose_plans += 1
            self.unreachable_plans = 0
            self._plan(tick, pose)
            return
        if not fronts and loose and tick >= self.trail_until and \
                self._has_frontier(cells, grid.window):
            # None on the looser rule either: the rover stands where the map has no way out
            # (generate(777), seed 6: stuck by a wall at 173 s in a corner it reached past cells
            # decided obstacle, it searched and went home at 199 s with 40 % mapped, the way
            # home found through the cells driven through). The way it came is a way out: for
            # the rest of the looser rule's time, plan through those cells too.
            log.info("%s: no frontier reachable on the looser rule at %.1f s: planning through "
                     "the cells driven through", self.name, self.sim_time)
            self.trail_until = self.loose_until
            self.trail_plans += 1
            self.unreachable_plans = 0
            self._plan(tick, pose)
            return
        self.unreachable_plans = 0
        if closer or (self.pays_first_round and self.rover.sample_count == 0):
            # the second round (or the first, with pays_first_round): only the frontiers that
            # pay for their trip
            fronts = [f for f in fronts if self.pays(f)]
        if not fronts and self.rover.sample_count == 0 and self._look_closer(tick, pose):
            return
        if self.rover.sample_count > 0 and self._far_rock_trip(grid, pose, tick, bool(fronts)):
            return
        # searching a pocket (below), the pockets' hidden sand and their cells
        pocket, sand, pockets = False, None, None
        if fronts and self.pocket_detour is not None and self.rover.sample_count > 0:
            # A pocket close by, in a part of the map already explored (no frontier within
            # pocket_settled m), while exploring: looked into now, not on a trip back once the
            # map is done.
            beside, sand, pockets = self._pocket_cells(grid)
            beside &= costs <= self.pocket_detour
            if beside.any():
                beside &= ndimage.distance_transform_edt(~cells) > self.pocket_settled
            near = frontier_clusters(beside, costs, pose=pose, turn_weight=self.turn_weight,
                                     window=grid.window) if beside.any() else []
            if near:
                fronts, pocket = near, True
        if not fronts:
            # A rock seen is never given up while time remains: try it again (each approach
            # picks the side with the most room, see _rock_cell).
            retry = [r for r in self.grid.rocks.rocks
                     if r.state == "abandoned" and r.attempts < self.rock_attempts and r.confirmed]
            if retry and self.rover.sample_count > 0 and self.sim_time < self.time_budget:
                for r in retry:
                    r.state = "pending"
                self.path = None
                return
            if self.rover.sample_count > 0:
                # The map is done but samples are missing: they sit at wall feet the camera has
                # not looked at from close (a nook, behind a boulder), or behind a frontier too
                # small to explore for the map (a pocket off a corridor). Visit those next.
                # First, sand glimpsed in the shadow of obstacles: the map took it for known
                # wall from the faces of the obstacles in front of it (a passage behind
                # boulders, a whole region behind it on generate(11), seed 0).
                # Those with stale_area m^2 or more unknown behind them (a wall foot's shadow
                # has the wall's interior behind it, known: no sand votes there).
                fronts = [f for f in self._shadow_fronts(grid, costs, pose)
                          if f.behind >= self.stale_area]
                # Next, pockets with sand glimpsed in them that no frame has shown in plain
                # view from close (a notch between boulders at a wall foot, seen only past the
                # boulders' faces): each is looked into from beside it (see _decide). Once
                # chosen, a pocket's goal is kept till reached or given up: a glance in passing
                # clears the sand glimpsed but rarely shows a sample at the pocket's back.
                kept, self._pocket_look = self._pocket_look, None
                if not fronts and kept is not None:
                    (px, py), _ = kept
                    if not self.exhausted[py, px] and np.isfinite(costs[py, px]):
                        self._pocket_look = kept
                        self._set_path((px, py), tick)
                        return
                if not fronts:
                    beside, sand, pockets = self._pocket_cells(grid)
                    fronts = frontier_clusters(beside, costs, pose=pose,
                                               turn_weight=self.turn_weight, window=grid.window)
                    pocket = bool(fronts)
                if not fronts:
                    fronts = frontier_clusters(self._search_cells(grid) | cells, costs, pose=pose,
                                               turn_weight=self.turn_weight, window=grid.window)
                if fronts and not self.searching:
                    log.info("%s: map explored at %.1f s, %d sample(s) missing: searching the "
                             "wall feet", self.name, self.sim_time, self.rover.sample_count)
                self.searching = bool(fronts)
                self.searched |= self.searching
        if not fronts:
            # Every sample in, no frontier left: last, sand glimpsed in the shadow of obstacles
            # when what lies behind pays for the trip (a narrow side passage whose near wall
            # hid its floor: its mouth "known" from the wall's faces, generate(4567), seed 7
            # went home with two such passages unseen, 94 % mapped).
            if shadow is None:
                shadow = self._shadow_paying(closer, grid, costs, pose)
            if shadow:
                fronts = shadow
                self.shadow_plans += 1
        if not fronts:
            self.frontiers_exhausted = True
            self._go_home("all samples collected, no frontier left" if self.rover.sample_count == 0
                          else "no frontier left, searched")
            self._plan(tick, pose)
            return
        chosen = fronts[0]
        if self.goal is not None:  # hysteresis: keep the current frontier unless much worse
            for f in fronts:
                d = np.hypot(f.cells[:, 1] - self.goal[0], f.cells[:, 0] - self.goal[1]).min()
                if d <= self.keep_radius:
                    if f.score <= fronts[0].score + self.keep_margin:
                        chosen = f
                    break
        if self.goal is None or chosen.goal != self.goal:
            if self.goal is None or math.hypot(chosen.goal[0] - self.goal[0],
                                               chosen.goal[1] - self.goal[1]) > 3.0:
                self.goal_since, self._goal_left = tick, math.inf
        goal, point = chosen.goal, None
        if pocket:
            if self.pocket_view:
                goal, point = self._pocket_view(chosen, sand, pockets, grid, costs)
            if point is None:
                point = self._pocket_point(goal, sand)
        self._set_path(goal, tick)
        if pocket:
            self._pocket_look = (goal, point)

    def frontiers(self, grid, costs: np.ndarray, known: np.ndarray, pose) -> tuple[np.ndarray, list]:
        """(frontier cells not given up, bool ``[y, x]``; their clusters best first, each with
        its ``behind``) on cost grid ``grid`` with the planner's ``costs`` from ``pose`` and the
        map's ``known`` cells: what a plan chooses among (``benchmarks/explorer_behind.py``
        looks at the same)."""
        cells = frontier_cells(grid.free, known, grid.window) & ~self.exhausted
        fronts = frontier_clusters(cells, costs, pose=pose, turn_weight=self.turn_weight,
                                   min_size=self.min_frontier, unknown=~known,
                                   behind_radius=self.behind_radius, min_behind=self.stale_area,
                                   window=grid.window)
        return cells, fronts

    def _look_closer(self, tick: int, pose) -> bool:
        """Start the second round of exploring, every sample in (see the class), and plan it;
        False when it has begun already."""
        if self.close_looks_at is not None:
            return False
        self.close_looks_at = self.sim_time
        log.info("%s: frontiers explored at %.1f s: looking closer at the sand glimpsed",
                 self.name, self.sim_time)
        self._plan(tick, pose)
        return True

    def pays(self, front) -> bool:
        """Whether a frontier is worth its trip: the unknown area behind it (m^2) is at least
        ``stale_area`` plus ``area_per_metre`` per metre of path cost to it."""
        return front.behind is not None and \
            front.behind >= self.stale_area + self.area_per_metre * front.cost

    def _far_rock_trip(self, grid, pose, tick: int, exploring: bool) -> bool:
        """Drive to look at the cheapest far sighting left (``EvidenceGrid.far_rocks``, with
        ``EvidenceGrid.far_range`` set; none otherwise) and return True; False when there is
        none to visit.

        A far sighting is done once a rock is catalogued near it (within 3 m, or half the
        range it was seen from: its range is the uncertain part, 6 m off from 12 m in
        generate(1013), seed 7), once the rover has looked
        at it from within ``far_look`` m (it lay within ``far_look_angle`` of the nose: a
        rock there would be within ``rock_range`` and catalogued), or after ``far_attempts``
        trips. While frontiers remain (``exploring``) only one within ``far_detour`` of path
        cost is visited; once none is left, any reachable. The trip ends at a free cell
        within ``far_look`` - 1.5 m of it (one with a clear line to it if any), and the rover
        turns to face it on arrival (as into a pocket, see ``_pocket_yaw``)."""
        target, self._far_target = self._far_target, None
        if target is not None and self._pocket_look is not None and \
                self._pocket_look[1] == (target.x, target.y):
            self._pocket_look = None  # that trip is over (planned again below if not)
        far = self.grid.far_rocks.pending(min_sightings=1)
        if not far:
            return False
        x, y, yaw = pose
        rocks = self.grid.rocks.rocks
        free = grid.free & ~self.exhausted
        best, best_score = None, math.inf
        for hint in far:
            if any(r.distance(hint.x, hint.y) <= max(3.0, hint.last_range / 2.0) for r in rocks):
                hint.state = "abandoned"
                continue
            d = hint.distance(x, y)
            bearing = math.degrees(math.atan2(hint.y - y, hint.x - x))
            if d <= self.far_look and abs(wrap_degrees(bearing - yaw)) <= self.far_look_angle:
                hint.state = "abandoned"
                continue
            if hint.attempts >= self.far_attempts:
                hint.state = "abandoned"
                continue
            cell = self.planner.best_cell_near(hint.x, hint.y, self.far_look - 1.5, free,
                                               sight=self.grid.obstacle, sight_slack=1.0) or \
                self.planner.best_cell_near(hint.x, hint.y, self.far_look - 1.5, free)
            if cell is None:
                continue
            cost = self.planner.cost_to(cell)
            if (not exploring or cost <= self.far_detour) and cost < best_score:
                best, best_score = (hint, cell), cost
        if best is None:
            return False
        hint, cell = best
        if hint is not target:
            hint.attempts += 1
            self.far_trips += 1
        if self.goal is None or math.hypot(cell[0] - self.goal[0], cell[1] - self.goal[1]) > 3.0:
            self.goal_since, self._goal_left = tick, math.inf
        self._far_target = hint
        self._set_path(cell, tick)
        self._pocket_look = (cell, (hint.x, hint.y))
        return True

    def _far_trip_over(self, goal: tuple[int, int]) -> bool:
        """Whether ``goal`` (x, y), reached or given up, ended a trip to a far sighting
        (``_far_rock_trip``): then that sighting is done, and the cells round the goal are
        not marked explored (the trip was for the sighting, not for a frontier there)."""
        far = self._far_target
        if far is None or self._pocket_look is None or self._pocket_look[0] != goal:
            return False
        far.state = "abandoned"
        self._far_target = self._pocket_look = None
        return True

    def _shadow_fronts(self, grid, costs: np.ndarray, pose) -> list:
        """Frontiers of sand glimpsed in the shadow of obstacles (``EvidenceGrid.known(shadows=True)``),
        best first, each with the unknown area behind it (on that rule)."""
        unseen = ~self.grid.known(shadows=True)
        hidden = frontier_cells(grid.free, ~unseen, grid.window) & ~self.exhausted
        if not hidden.any():
            return []
        return frontier_clusters(hidden, costs, pose=pose, turn_weight=self.turn_weight,
                                 unknown=unseen, behind_radius=self.behind_radius,
                                 window=grid.window)

    def _shadow_paying(self, closer: bool, grid, costs: np.ndarray, pose) -> list:
        """The frontiers of shadowed sand that pay for their trip (``pays``), best first, once
        every sample is in and the second round has begun (``closer``) with ``shadow_last``;
        else none."""
        if not (closer and self.rover.sample_count == 0 and self.shadow_last):
            return []
        return [f for f in self._shadow_fronts(grid, costs, pose) if self.pays(f)]

    def _exploring_stale(self, tick: int, fronts: list) -> bool:
        """Whether exploring no longer pays: every sample is in, no frontier left pays for its
        trip (``pays``), and the navigable map grew by less than ``stale_gain`` over the last
        ``stale_after`` s of that (the clock restarts while samples remain, so the time spent
        fetching the last one does not count)."""
        count = int(np.count_nonzero(self.grid.navigable))
        if self._gain_ref is None or self.rover.sample_count > 0 or \
                count >= self._gain_ref[1] * (1.0 + self.stale_gain):
            self._gain_ref = (tick, count)
            return False
        if any(self.pays(f) for f in fronts):
            return False
        return tick - self._gain_ref[0] > self.stale_after * self.fps

    @staticmethod
    def _reachable_cell_nearest(costs: np.ndarray, point, own: tuple[int, int]) -> tuple[int, int] | None:
        """The reachable cell (finite ``costs``) closest to world ``point`` (m), or None when
        that is the rover's own cell ``own`` (x, y)."""
        ys, xs = np.nonzero(np.isfinite(costs))
        if len(xs) == 0:
            return None
        i = int(np.argmin(np.hypot(xs + 0.5 - point[0], ys + 0.5 - point[1])))
        cell = (int(xs[i]), int(ys[i]))
        return None if cell == own else cell

    def _search_cells(self, grid) -> np.ndarray:
        """Free cells next to a wall foot (a non-free cell beside a free one) that no level frame
        has shown from within ``EvidenceGrid.close_range`` m yet, excluding cells given up.
        Worked on ``grid.window``, which holds the free cells and their neighbours."""
        out = np.zeros(grid.free.shape, bool)
        if grid.window is None:  # nothing free
            return out
        w = grid.window
        free = grid.free[w]
        foot = ~free & ndimage.binary_dilation(free, structure=EIGHT) & \
            (self.grid.seen_close[w] < self.search_seen)
        out[w] = free & ndimage.binary_dilation(foot, structure=EIGHT) & ~self.exhausted[w]
        return out

    def _pocket_cells(self, grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free cells beside a pocket, the pockets' hidden sand, the pockets' cells), bool
        ``[y, x]``.

        Hidden: a cell not free that no level frame has shown in plain view from within
        ``EvidenceGrid.close_range`` m (``seen_clear`` under ``search_seen``: seen from close
        only past an obstacle's face, if at all). Sand glimpsed: ``pocket_nav`` navigable votes
        or more. A pocket is the group of cells not free, each hidden or with sand glimpsed,
        reached from a free cell in at most ``pocket_depth`` steps through such cells, that
        holds hidden sand: a sample there is hidden from every view the rover had (a notch
        between boulders at a wall foot, seen past their faces; its mouth may have been seen
        plainly). A wall's interior is no pocket: no sand is glimpsed there, and its foot, seen
        in plain view without sand, seals it off. Cells given up (``exhausted``) are not beside
        any pocket."""
        beside = np.zeros(grid.free.shape, bool)
        hidden_sand = np.zeros(grid.free.shape, bool)
        pockets = np.zeros(grid.free.shape, bool)
        if grid.window is None:  # nothing free
            return beside, hidden_sand, pockets
        k = self.pocket_depth + 1
        rows, cols = grid.window
        w = (slice(max(rows.start - k, 0), rows.stop + k),
             slice(max(cols.start - k, 0), cols.stop + k))
        free = grid.free[w]
        hidden = ~free & (self.grid.seen_clear[w] < self.search_seen)
        sand = ~free & (self.grid.nav[w] >= self.pocket_nav)
        reached, through = free, hidden | sand
        for _ in range(self.pocket_depth):
            reached = reached | (ndimage.binary_dilation(reached, structure=EIGHT) & through)
        found = reached & ~free
        labels, _ = ndimage.label(found, structure=EIGHT)
        held = np.unique(labels[found & hidden & sand])
        found = np.isin(labels, held[held > 0])
        hidden_sand[w] = found & hidden & sand
        pockets[w] = found
        beside[w] = free & ndimage.binary_dilation(found, structure=EIGHT) & ~self.exhausted[w]
        return beside, hidden_sand, pockets

    def _pocket_view(self, chosen, sand: np.ndarray, pockets: np.ndarray, grid,
                     costs: np.ndarray) -> tuple[tuple[int, int], tuple[float, float] | None]:
        """(goal (x, y), point (x, y) m to look at) for a look into the pocket beside search
        goal ``chosen.goal`` (``pocket_view``): the pocket's hidden sand (``sand``) within
        ``POCKET_NEAR`` m of that goal is looked at from the reachable free cell that sees the most of it
        between ``pocket_view_range`` m (a straight line through free cells and the pockets'
        own, ``pockets``, only), ties to the cheaper; the point is the mean of the sand it
        sees. The cheapest cell beside a notch often looks at its side wall, not into it, or
        is too close for the camera (generate(2718), seed 5: a look from 3.4 m south of a
        sample in a notch that opens east). (chosen.goal, None) when no cell sees any."""
        gx, gy = chosen.goal
        ys, xs = np.nonzero(sand)
        keep = np.hypot(xs - gx, ys - gy) <= POCKET_NEAR
        ys, xs = ys[keep], xs[keep]
        if len(ys) == 0:
            return chosen.goal, None
        near, far = self.pocket_view_range
        r = int(math.ceil(far)) + 1
        y0, y1 = max(int(ys.min()) - r, 0), min(int(ys.max()) + r + 1, sand.shape[0])
        x0, x1 = max(int(xs.min()) - r, 0), min(int(xs.max()) + r + 1, sand.shape[1])
        cy, cx = np.nonzero(grid.free[y0:y1, x0:x1] & np.isfinite(costs[y0:y1, x0:x1]) &
                            ~self.exhausted[y0:y1, x0:x1])
        cy, cx = cy + y0, cx + x0
        blocks = ~(grid.free | pockets)
        d = np.hypot(xs[None, :] - cx[:, None], ys[None, :] - cy[:, None])  # (cells, sand)
        sees = (d >= near) & (d <= far)
        for j in range(len(xs)):  # of the cells in range of each sand cell, those in sight
            i = np.flatnonzero(sees[:, j])
            if len(i):
                sees[i, j] = line_of_sight(cx[i] + 0.5, cy[i] + 0.5, xs[j] + 0.5, ys[j] + 0.5,
                                           blocks)
        counts = sees.sum(axis=1)
        if not counts.any():
            return chosen.goal, None
        best = np.lexsort((costs[cy, cx], -counts))[0]  # the most sand seen, then the cheapest
        seen = sees[best]
        return (int(cx[best]), int(cy[best])), (float(xs[seen].mean()) + 0.5,
                                                float(ys[seen].mean()) + 0.5)

    @staticmethod
    def _pocket_point(goal: tuple[int, int], sand: np.ndarray) -> tuple[float, float]:
        """The point (x, y) m to look at from search goal ``goal`` (x, y) beside a pocket: the
        mean of the pocket's hidden sand (``sand``, bool ``[y, x]``) within ``POCKET_NEAR`` m of
        the goal, else its nearest cell's centre."""
        ys, xs = np.nonzero(sand)
        d = np.hypot(xs - goal[0], ys - goal[1])
        near = d <= POCKET_NEAR
        if not near.any():
            near = d == d.min()
        return float(xs[near].mean()) + 0.5, float(ys[near].mean()) + 0.5

    def _looking_into_pocket(self) -> bool:
        """Whether the look under way (``self.look``) is into a pocket beside a search goal."""
        return self.look is not None and self._pocket_look is not None and \
            self._pocket_look[0] == self.look[2]

    def _pocket_yaw(self, goal: tuple[int, int], pose) -> float | None:
        """The yaw (deg) to face to look into the pocket beside search goal ``goal`` (x, y)
        just reached (``_pocket_look``); None when that goal is no pocket's, or the pocket is
        within ``look_done_angle`` of the nose already."""
        if self._pocket_look is None or self._pocket_look[0] != goal:
            return None
        tx, ty = self._pocket_look[1]
        yaw = math.degrees(math.atan2(ty - pose[1], tx - pose[0]))
        return yaw if abs(wrap_degrees(yaw - pose[2])) > self.look_done_angle else None

    def _has_frontier(self, cells: np.ndarray, window: tuple[slice, slice] | None = None) -> bool:
        """Whether ``cells`` hold a frontier cluster worth a trip (``min_frontier`` cells or
        more), reachable or not; ``window`` holds all of them (``CostGrid.window``)."""
        if window is not None:
            cells = cells[window]
        if not cells.any():
            return False
        labels, n = ndimage.label(cells, structure=EIGHT)
        return bool(n) and int(np.bincount(labels.ravel())[1:].max()) >= self.min_frontier

    def _rock_cell(self, rock: Rock, grid, blocked: np.ndarray) -> tuple[int, int] | None:
        """Where to drive to collect ``rock``: the nearest reachable free cell within 2.5 m,
        else within ``rock_reach`` m with a clear line to the rock (a rock in a nook: the path
        ends straight at it), else, once only the search is left, any within ``rock_reach`` m.
        A rock given up before is approached by the side with the most free space round it,
        away from the cells its earlier approaches ended at."""
        retry = rock.attempts > 0
        room = grid.clearance if retry else None
        avoid = rock.approaches if retry else None
        near = self.planner.best_cell_near
        cell = near(rock.x, rock.y, 2.5, grid.free, room=room, avoid=avoid) or \
            near(rock.x, rock.y, self.rock_reach, grid.free, sight=self.grid.obstacle | blocked,
                 sight_slack=2.0, room=room, avoid=avoid)
        if cell is None and (self.searching or retry):  # the last resort: straight in from nearby
            cell = near(rock.x, rock.y, self.rock_reach, grid.free, room=room, avoid=avoid) or \
                near(rock.x, rock.y, self.rock_reach, grid.free)
        return cell

    def _set_path(self, goal: tuple[int, int] | None, tick: int) -> None:
        old = self.goal
        if goal is not None and (old is None or math.hypot(goal[0] - old[0], goal[1] - old[1]) > 3.0):
            self.goal_moved_at = tick
        self.goal = goal
        self.path = None if goal is None else self.planner.path_to(goal)
        self.follower.reset()

    def _home_direct(self, pose, speed) -> Command:
        """No path home on the map: drive straight at the start (slowly)."""
        path = np.array([pose[:2], self.start_pose[:2]])
        return self.follower.command(pose, speed, path, 1.0, stop_at_end=True)

    # ------------------------------------------------------------------ rocks
    def _approach(self, tick: int, pose, speed: float) -> Command | None:
        """The final metres to a rock, steering at it directly; None = follow the path."""
        rock = self.target_rock
        if rock is None or rock.state != "pending":
            self.mode = "explore"
            return None
        if tick - self.approach_since > self.approach_timeout * self.fps:
            self._abandon_rock("timeout")
            return None
        if tick < self.backoff_until:
            return Command(-0.3, 0.0, 0.0)
        # Close up, the latest sighting (from a few metres, in this frame) beats the average.
        aim = (rock.x, rock.y)
        if rock.last_xy is not None and tick - rock.last_seen <= int(0.5 * self.fps) and \
                rock.last_range < 3.0:
            aim = rock.last_xy
        fx, fy = to_rover_frame(pose, aim)
        dist = math.hypot(fx, fy)
        if dist > self.final_approach:
            return None
        bearing = math.degrees(math.atan2(fy, fx))
        if fx < 0.6 or (dist < 1.0 and abs(bearing) > 35.0):  # overshot or beside it: back off
            self.backoff_until = tick + int(1.2 * self.fps)
            return Command(-0.3, 0.0, 0.0)
        if abs(bearing) > 18.0:
            if abs(speed) > 0.2:
                return Command(0.0, 2.0, 0.0)
            return Command(0.0, 0.0, math.copysign(min(MAX_STEER, max(4.0, abs(bearing))), bearing),
                           turning_in_place=True)
        target = clamp(0.6 * (fx - 0.75), 0.25, 0.9)
        steer = clamp(1.2 * bearing, -MAX_STEER, MAX_STEER)
        throttle, brake = self.follower.speed_command(speed, target)
        return Command(throttle, brake, steer)
