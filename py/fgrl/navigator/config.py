"""The navigator's planner settings: one dataclass, every default in one place."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from fgrl.cli import ConfigError, check_bounds


@dataclass(frozen=True)
class PlannerConfig:
    """How the planner (fgrl.navigator.planner) turns what the robot has seen into a waypoint.
    Defaults chosen on train-stream layouts of concave-walls and concave-bays, seed 0 (never on
    evaluation episodes)."""

    cell: float = 0.15
    """The grid's cell [m]."""
    margin: float = 1.5
    """How far the grid reaches beyond the robot, the goal and every point seen [m]: room to plan
    round the end of a wall seen from one side."""
    wall: float = 0.25
    """Cells nearer than this to a seen point are never crossed [m]: the scan's points lie up to
    0.46 m apart on a wall 3.5 m away (24 beams over 180 degrees), so a gap narrower than twice
    this between two of them is taken for a wall."""
    keep_clear: float = 0.6
    """Cells nearer than this to a seen point cost `near_cost` times their length [m]: the policy's
    collision distance is 0.5 m."""
    comfort: float = 1.1
    """From keep_clear out to this distance the cost falls linearly from `edge_cost` to 1 [m]: the
    way keeps to the middle of a passage, but not at the price of a long way round."""
    near_cost: float = 10.0
    """The cost factor of a cell nearer than keep_clear."""
    edge_cost: float = 2.0
    """The cost factor of a cell at keep_clear."""
    lookahead: float = 1.5
    """The waypoint lies up to this far along the planned way, as far as the straight line to it
    keeps clear [m] (fgrl.navigator.planner)."""
    longest_goal: float = 5.0
    """The goal distance in the policy's observation is at most this [m]. The way's length (and, in
    the field, the straight distance) can be far longer than any the policy trained with: the
    paper's robots start in the middle of a 10 m arena with the goal in a corner, 4.95 m away.
    Sent 12 m along a way round a U, FL-TD3 stalls in the open until the episode times out; capped,
    it drives on (train-stream layouts of seed 0, navigator:FL-TD3: concave-walls 94 -> 97%,
    concave-crosses 97 -> 99%, the layouts with detour >= 1.5 10 -> 15 of 16)."""
    turn_from: float = 120.0
    """A waypoint further off the heading than this turns the robot on the spot towards it, on the
    side it lies on, until it is within turn_until [deg]; 180: never (the learned policy always
    drives). The paper's policy, trained with goals all round, dithers with one behind it: with a
    wall ahead it takes up to 20 s to turn round (train-stream layouts of concave-bays, seed 0)."""
    turn_until: float = 45.0
    """[deg]"""
    brake_from: float = 1.0
    """Nearer than this to the nearest return of the scan, the policy's speed is capped, the cap
    falling linearly from the top speed to brake_floor of it at the collision distance [m]; 0: never.
    Most of the navigator's collisions on long detours were side-swipes at 0.7-1 m/s, turning away
    from a wall 40-90 degrees off the heading (tuning set, docs/navigator.md: 28 -> 20 collisions of
    201 episodes, 150 -> 158 won). A policy file from before the brake had none (from_dict)."""
    brake_floor: float = 0.1
    """[fraction of v_max]"""
    stall_turn: float = 0.0
    """The robot standing (below fgrl.navigator.STILL_SPEED) this long with the waypoint more than
    turn_until off its heading turns on the spot towards it, as for one behind [s]; 0: never. The
    policy, sent through a gap 70-90 degrees to its side, can freeze there for the whole episode
    (tuning set, docs/navigator.md: 2 s won 2 episodes of 201 and lost none). Off until the record is
    evaluated with it."""
    planning: bool = True
    """Plan the way; off, the waypoint is the goal itself (to measure what the turn and the brake do alone)."""
    range_factor: float = 0.999
    """A reading at or above this fraction of the LiDAR's range saw nothing."""

    def __post_init__(self) -> None:
        check_bounds(
            self,
            {"cell": (0.02, 0.5), "margin": (0.0, 10.0), "wall": (0.0, 2.0), "keep_clear": (0.0, 3.0),
             "comfort": (0.0, 5.0), "near_cost": (1.0, 1e6), "edge_cost": (1.0, 1e6), "lookahead": (0.05, 10.0),
             "longest_goal": (0.1, 100.0), "brake_from": (0.0, 10.0), "brake_floor": (0.0, 1.0),
             "range_factor": (0.5, 1.0), "turn_from": (0.0, 180.0), "turn_until": (0.0, 180.0),
             "stall_turn": (0.0, 600.0)},
        )  # fmt: skip
        if not self.wall <= self.keep_clear <= self.comfort:
            raise ConfigError(f"need wall <= keep_clear <= comfort, not {self.wall}, {self.keep_clear}, {self.comfort}")
        if self.turn_until > self.turn_from:
            raise ConfigError(f"need turn_until <= turn_from, not {self.turn_until} > {self.turn_from}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> PlannerConfig:
        """The settings a policy file recorded; ConfigError for a name this version does not know. A
        setting the file lacks takes its value of before it existed (ADDED_SINCE), not its default:
        a file's navigator drives as it did when it was written."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown planner settings {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        return cls(**(ADDED_SINCE | values))


ADDED_SINCE = {"brake_from": 0.0, "stall_turn": 0.0}
"""Settings added after policy files first recorded PlannerConfig, each with the value that means
the navigator those files were written with."""
