"""The experiments of Section IV: their conditions, noise models and the paper's numbers.

Every condition is fixed here, once, for all runs and seeds; nothing is chosen per condition
to match the paper. Conditions of one experiment share the random numbers of a run index
(common random numbers), so their differences come from the condition, not from the draw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dhc_ros.core.control import ControllerConfig
from dhc_ros.core.scenario import CAMERAS, CameraModel, Scenario, paper_scenario

__all__ = [
    'EXACT_N_LEVELS',
    'EXACT_N_SUFFIX',
    'EXPERIMENTS',
    'NAMES',
    'Condition',
    'Experiment',
    'boundary_camera',
    'draw_normal',
    'draw_normal_counted',
    'experiment',
]

# The camera of every experiment but 'boundary' (scenario.py: a real 640x480 calibration).
PAPER_CAMERA = CAMERAS['tum_freiburg1']
# Half field of view of the boundary experiment's camera, degrees.
BOUNDARY_HALF_FOV_DEG = 85.0
# Strong error of the boundary experiment: factors 1 +- 2 on n1 and n3 (an error up to 2|n_i|).
STRONG_FACTORS = (-1.0, 3.0)
# Section IV-A's factors.
NORMAL_FACTORS = (0.6, 1.4)
_REDRAWS = 1000


def boundary_camera() -> CameraModel:
    """The paper camera's focal lengths on an image wide enough for +-85 degrees.

    Near the limits of condition (17) the camera looks along the wall; with a 64 degree field
    of view the goal's features leave the image before the law has a chance to be stable or
    not. A wider image keeps the pixel scale (so a pixel means the same angle) and leaves only
    the limit the paper's condition is about: points behind the camera.
    """
    c = PAPER_CAMERA
    t = math.tan(math.radians(BOUNDARY_HALF_FOV_DEG))
    w, h = 2 * round(c.fx * t), 2 * round(c.fy * t)
    return CameraModel(c.fx, c.fy, w / 2.0, h / 2.0, w, h, f'{c.name}-wide{2 * BOUNDARY_HALF_FOV_DEG:g}')


@dataclass(frozen=True)
class Condition:
    """One row of an experiment's table.

    Attributes:
        key: short name, unique within the experiment (used in results.json and the CSV).
        label: the row label of the table (markdown).
        scenario: start, goal, wall and camera.
        laws: the vehicles of a run (sim.LAWS); two laws are simulated concurrently with the
            same noise (Section IV-C).
        n_factors: range of the independent uniform factors on n1 and n3.
        pixel_noise: range (low, high) of the uniform pixel noise nu_f on each coordinate.
        feature_spacing: spacing of the feature grid on the wall, metres.
        paper: the paper's numbers for this row (or a sentence), for the comparison.
    """

    key: str
    label: str
    scenario: Scenario
    laws: tuple[str, ...]
    n_factors: tuple[float, float]
    pixel_noise: tuple[float, float]
    feature_spacing: float
    paper: dict

    @property
    def grid(self) -> tuple[int, int]:
        """(columns, rows) of the feature grid: the wall divided at feature_spacing."""
        w, h = self.scenario.wall_size
        return int(round(w / self.feature_spacing)) + 1, int(round(h / self.feature_spacing)) + 1

    def describe(self) -> dict:
        """The condition as plain JSON-ready values."""
        sc = self.scenario
        n, d = sc.goal_normal()
        gamma = math.atan2(n[2], n[0])
        alpha0 = sc.start[2] - sc.goal[2]
        cam = sc.camera
        return {
            'key': self.key, 'label': self.label, 'laws': list(self.laws),
            'goal': list(sc.goal), 'start': list(sc.start),
            'plane': {'coefficients_a_b_c': list(sc.plane_coefficients),
                      'wall_center': list(sc.wall_center), 'wall_size_m': list(sc.wall_size)},
            'n_true': [float(v) for v in n], 'd_true': float(d),
            'gamma_deg': math.degrees(gamma), 'alpha0_deg': math.degrees(alpha0),
            'gamma_minus_alpha0_deg': math.degrees(gamma - alpha0),
            'camera': {'name': cam.name, 'fx': cam.fx, 'fy': cam.fy, 'cx': cam.cx, 'cy': cam.cy,
                       'width': cam.width, 'height': cam.height},
            'feature_grid': list(self.grid), 'feature_spacing_m': self.feature_spacing,
            'n_factor_range': list(self.n_factors), 'pixel_noise_range_px': list(self.pixel_noise),
            'paper': self.paper,
        }


@dataclass(frozen=True)
class Experiment:
    """An experiment of Section IV: a table of conditions."""

    name: str
    section: str
    title: str
    table: str  # 'reach' (Table I format) or 'compete' (Table II format)
    conditions: tuple[Condition, ...]
    paper_summary: str


def draw_normal(rng: np.random.Generator, n, factors: tuple[float, float]) -> np.ndarray:
    """The erroneous normal n_hat = (f1 n1, 0, f3 n3) with f1, f3 uniform in factors (IV-A).

    See draw_normal_counted, which also says how many draws were refused.
    """
    return draw_normal_counted(rng, n, factors)[0]


def draw_normal_counted(rng: np.random.Generator, n, factors: tuple[float, float]) -> tuple[np.ndarray, int]:
    """n_hat = (f1 n1, 0, f3 n3) with f1, f3 uniform in factors, and the number of refused draws.

    n1 and n3 get independent factors (with one factor the error would cancel, Eq. 15). A
    draw the controller refuses (n_hat3 <= 0: the goal camera could not see such a plane, or
    all denominators of Eq. 10 vanish) is drawn again, and the run counts those redraws: such
    a draw never becomes a run, so it is never counted as a failure. Only the strong error of
    the boundary experiment can produce one (f3 <= 0 for a quarter of the factors in [-1, 3]).

    Raises:
        ValueError: if no acceptable normal turns up in 1000 draws.
    """
    lo, hi = factors
    for redraws in range(_REDRAWS):
        f1, f3 = rng.uniform(lo, hi, size=2)
        n_hat = np.array([f1 * n[0], 0.0, f3 * n[2]])
        try:
            ControllerConfig(n=tuple(float(v) for v in n_hat))
        except ValueError:
            continue
        return n_hat, redraws
    raise ValueError(f'no usable normal from factors {factors} on n = {tuple(n)}')


def _paper_condition(key, label, laws, n_factors, pixel_noise, paper) -> Condition:
    return Condition(key, label, paper_scenario(), laws, n_factors, pixel_noise, 0.5, paper)


def _boundary_conditions() -> tuple[Condition, ...]:
    deg = math.radians
    cam = boundary_camera()
    # The paper's wall plane, 40 m long, so that it stays in view at grazing angles.
    def scen(goal, start):
        return Scenario(goal=goal, start=start, wall_center=(6.0, 4.0, 0.0), wall_size=(40.0, 12.0),
                        camera=cam)
    geometries = [
        # (key, label, goal, start); for this wall gamma = 135 deg - psi_goal and
        # gamma - alpha = 135 deg - psi.
        ('alpha-lower', 'gamma - alpha_0 = 1 deg', (2.0, 2.0, 0.0), (0.0, -8.0, deg(134.0))),
        ('alpha-upper', 'gamma - alpha_0 = 179 deg', (2.0, 2.0, 0.0), (-4.0, -4.0, deg(-44.0))),
        ('gamma-upper', 'gamma = 179 deg', (2.0, 2.0, deg(-44.0)), (-4.0, -4.0, deg(1.0))),
        # gamma = 1 deg (goal (2, 2, 134 deg), start (-4, -4, 89 deg)) is the mirror image of
        # gamma = 179 deg in the line y = x, which maps the wall onto itself: it gives the same
        # numbers with x and y swapped, so it is not run twice.
    ]
    unstable = {'claim': 'unstable (gamma or alpha within 1 deg of the limits and an error of about 2|n|)'}
    stable = {'claim': 'not stated (Theorem 1: stable inside (17) for any n with the right sign)'}
    paper = paper_scenario()
    out = [Condition('paper-strong', 'paper scenario (gamma = 135 deg, alpha_0 = 45 deg), factors [-1, 3]',
                     scen(paper.goal, paper.start), ('direct',), STRONG_FACTORS, (0.0, 0.0), 1.0,
                     {'claim': 'not stated (far from the limits; 100 % with factors [0.6, 1.4])'})]
    for key, label, goal, start in geometries:
        sc = scen(goal, start)
        out.append(Condition(f'{key}-moderate', f'{label}, factors [0.6, 1.4]', sc, ('direct',),
                             NORMAL_FACTORS, (0.0, 0.0), 1.0, stable))
        out.append(Condition(f'{key}-strong', f'{label}, factors [-1, 3]', sc, ('direct',),
                             STRONG_FACTORS, (0.0, 0.0), 1.0, unstable))
    return tuple(out)


# Table II's rows run once more with the exact normal (factors [1, 1]), not in the paper: with
# common random numbers each such run sees the same pixel noise as the 10 %-error run of the
# same index, so the two rows differ only by the normal's error. Three of the six levels (the
# lowest, Fig. 5's and the highest), to keep `dhc experiments all` within 10 minutes.
EXACT_N_LEVELS = ((-0.1, 0.1), (-0.75, 0.75), (-2.0, 2.0))
EXACT_N_SUFFIX = ',n=exact'

_COMPETE_LEVELS = (
    ((-0.1, 0.1), 673, 327), ((-0.2, 0.25), 770, 230), ((-0.5, 0.5), 537, 463),
    ((-0.75, 0.75), 663, 337), ((-1.0, 1.0), 663, 337), ((-2.0, 2.0), 520, 480),
)


def _build() -> dict[str, Experiment]:
    exps = [
        Experiment(
            'normal-error', 'IV-A', 'Robustness against errors of n', 'reach',
            (_paper_condition('n-factors-0.6-1.4', 'n1, n3 factors in [0.6, 1.4]', ('direct',),
                              NORMAL_FACTORS, (0.0, 0.0),
                              {'reached': 1000, 'not_reached': 0, 'convergence_rate': 1.0}),),
            'convergence rate 100 % in 1000 runs'),
        Experiment(
            'boundary', 'IV-A', 'Near the limits of the visibility condition (17)', 'reach',
            _boundary_conditions(),
            'unstable when gamma or alpha is within 1 deg of the limits and the error is about 2|n|'),
        Experiment(
            'alpha', 'IV-B', 'Necessity of measuring alpha (Table I)', 'reach',
            (_paper_condition('alpha_s=alpha_0', 'alpha_s = alpha_0', ('direct_alpha0',),
                              (0.8, 1.2), (-1.0, 1.0),
                              {'reached': 996, 'not_reached': 4, 'mean_dx': 0.037, 'mean_dy': 0.017,
                               'mean_dpsi': 0.023}),
             _paper_condition('alpha_s=0', 'alpha_s = 0', ('direct',), (0.8, 1.2), (-1.0, 1.0),
                              {'reached': 996, 'not_reached': 4, 'mean_dx': 0.024, 'mean_dy': 0.024,
                               'mean_dpsi': 0.031})),
            '996 of 1000 reached for both alpha_s = alpha_0 and alpha_s = 0'),
        Experiment(
            'compete', 'IV-C', 'Direct control C_D vs decomposition C_H (Table II)', 'compete',
            tuple(_paper_condition(f'nu_f=[{lo:g},{hi:g}]', f'nu_f in [{lo:g}, {hi:g}]',
                                   ('direct', 'decomposition'), (0.9, 1.1), (lo, hi),
                                   {'cd_wins': cd, 'cd_closest': 0, 'ch_wins': ch, 'ch_closest': 0})
                  for (lo, hi), cd, ch in _COMPETE_LEVELS)
            + tuple(_paper_condition(f'nu_f=[{lo:g},{hi:g}]{EXACT_N_SUFFIX}',
                                     f'nu_f in [{lo:g}, {hi:g}], exact n', ('direct', 'decomposition'),
                                     (1.0, 1.0), (lo, hi), {})
                    for lo, hi in EXACT_N_LEVELS),
            'C_D wins 520-770 of 1000 per noise level, the target always reached, strong jitter '
            'of psi with C_H (Fig. 5)'),
    ]
    return {e.name: e for e in exps}


EXPERIMENTS: dict[str, Experiment] = _build()
NAMES: tuple[str, ...] = tuple(EXPERIMENTS)


def experiment(name: str) -> Experiment:
    """The experiment of that name.

    Raises:
        ValueError: naming the known experiments, for an unknown name.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f'unknown experiment {name!r}; known: {", ".join(NAMES)}, all')
    return EXPERIMENTS[name]
