"""The paper's constants, in one place: its scenario (Section IV) and its arrival tolerance.

The scenario (core/scenario.paper_scenario), the law-only loop, the experiments, the closed-loop
runner and the demo read these names; none repeats a number.
"""

from __future__ import annotations

import math

__all__ = ['GOAL', 'L_E', 'START', 'WALL']

# Section IV: the goal and start poses (x, y, psi) and the wall a x + b y + c = 0.
GOAL = (2.0, 2.0, 0.0)
START = (-4.0, -4.0, math.pi / 4)
WALL = (1.0, 1.0, -10.0)

# Section IV-A: "reached" when the Euclidean distance of (x, y, psi) to the goal is below l_e.
L_E = 0.05
