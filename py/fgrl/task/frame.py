"""Where each number of one decision's frame sits: the one description that the observation
(fgrl.task.observation), its decoding, the spaces (fgrl.task.env), the replay's augmentations
(fgrl.rl.augment, fgrl.agent.learner) and the classical controllers read.

    [range of beam 0 .. beam B-1, goal distance, goal heading, v, w]
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FrameLayout:
    beams: int

    @property
    def ranges(self) -> slice:
        """The beams' ranges / range_max, beam 0 on the right."""
        return slice(0, self.beams)

    @property
    def distance(self) -> int:
        """The goal's distance / distance_scale."""
        return self.beams

    @property
    def heading(self) -> int:
        """The goal's heading offset / pi (positive: to the left)."""
        return self.beams + 1

    @property
    def v(self) -> int:
        """The robot's v / v_max."""
        return self.beams + 2

    @property
    def w(self) -> int:
        """The robot's w / w_max."""
        return self.beams + 3

    @property
    def size(self) -> int:
        return self.beams + 4

    def mirror(self) -> tuple[list[int], list[float]]:
        """Index and sign of each number in the frame's mirror image (left for right: beams reversed,
        heading and w negated; fgrl.rl.augment says why that is exact)."""
        index = [*range(self.beams - 1, -1, -1), self.distance, self.heading, self.v, self.w]
        sign = [1.0] * self.beams + [1.0, -1.0, 1.0, -1.0]
        return index, sign
