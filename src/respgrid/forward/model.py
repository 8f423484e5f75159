"""The forward sensor model p(z | m, x): its parameters, its layouts and its numba pieces.

A map is a set of cells, each occupied or free; an occupied cell carries a hidden surface
orientation: one of ``K`` normal directions over ``[0, pi)`` (a specular surface, a mirror at
the sonar's wavelength) or ``omni`` (a corner, an edge, a pole or a rough patch that answers
from every side). A reading from sensor pose ``x`` (the beam axis ``theta``, the cone of
half-angle ``half``) sees the map as follows (``docs/forward-map.md`` argues each piece):

- **cone and occlusion**: the cone is cut into range bins of one cell and :data:`SECTORS`
  angular sectors; sound reaches a cell only through the occupied cells before it in its own
  sector (transmission ``prod (1 - tau p)``), whatever their orientation;
- **specular physics** (the visibility model): a reached occupied cell whose normal faces the
  sensor answers with probability ``rho_hi`` when it lies within the visibility angle
  ``gamma`` of the beam axis, inside the beam's nominal cone or not (the echo of a smooth wall
  comes from the foot of its normal), ``rho_lo`` beyond it; a surface turned away answers
  ``rho_lo`` and an omni one ``rho_omni``, inside the nominal cone only. (The narrow-cone
  model, ``visibility=False``: ``rho_hi`` when the ray meets the surface within ``gamma`` of
  normal incidence inside the nominal cone, else ``rho_lo``);
- **first echo**: the reading's range is the distance of the answering cell of the first
  range bin in which some cell answered, with Gaussian range noise ``sigma(r)`` (each cell
  at its own distance; ``range_per_cell``);
- **multipath**: when nothing answered before the range, an echo still comes back with
  probability ``w_mp``: from a reflection path when the first surface in the cone, mirrored,
  shows a surface at the measured range (the sensor's image in that wall looks at it), else
  spread uniformly over the sensor's range;
- **spurious readings**: a share ``eps`` of echoes is uniform noise, a share ``eps_drop`` of
  the answers is lost (a no-echo reading in spite of a surface).
- **surface continuity** (the map's prior): a surface continues along its tangent and is one
  cell thick along its normal (:func:`continuity_log_prior`).

``gamma`` is estimated from the log's regions of constant range (:func:`sweep_visibility`)
or, without them, by EM (:func:`fit_answer_model`), ``rho_hi`` by EM; the others are fixed,
one set for every room.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.errors import ConfigError

__all__ = [
    "READING_COLUMNS",
    "SECTORS",
    "AnswerModel",
    "FitReport",
    "ForwardOptions",
    "continuity_log_prior",
    "fit_answer_model",
    "sweep_visibility",
]

# One row per reading, read by name in the kernels (forward/kernels.py).
READING_COLUMNS = ("x", "y", "theta", "r", "half", "rmin", "rmax", "no_echo")
C_X, C_Y, C_THETA, C_R, C_HALF, C_RMIN, C_RMAX, C_NO_ECHO = range(len(READING_COLUMNS))

# Angular sectors of a cone for occlusion: 16 over a 20 degree beam is 1.25 degrees, about
# 1.5 cells at 3 m, narrow enough that a wall covering part of the cone blocks only its part.
SECTORS = 16
# The response grids the EM may start from (ForwardOptions.start).
_START_METHODS = ("bayes", "dempster-shafer", "winner-take-all")
# Direction bins (over 2 pi) of the coverage bits, as a response grid with n = 8 has.
COVERAGE_BINS = 8
# How the readings of one group (consecutive readings from one sensor position, a sweep)
# count as evidence of a cell (ForwardOptions.redundancy), by the kernels' code: each on its
# own (the sum), or once per group (the mean or the largest over the group's readings that
# reach the cell).
REDUNDANCY = {"independent": 0, "mean": 1, "max": 2}
# Readings whose sensor lies within this distance (m) of the first of their run are a group.
GROUP_MOVE = 0.05


class AnswerModel(NamedTuple):
    """How a reached occupied cell answers, by the incidence of the ray on its surface.

    ``gamma_bins``: the critical angle in orientation bins (a ray within ``gamma_bins`` bins
    of the normal answers with ``rho_hi``); the angle is ``gamma_bins * pi / K``.
    """

    gamma_bins: int
    rho_hi: float
    rho_lo: float
    rho_omni: float
    facing_bins: int = 0
    # The facing surface's answer falls with the off-axis angle within gamma (per rad^2;
    # 0: one rate, rho_hi, at every angle): facing_rate.
    falloff: float = 0.0

    @property
    def window(self) -> int:
        """Half-width (in bins, a box of ``2 window - 1``) of the normals that answer a ray:
        ``facing_bins`` in the visibility model, ``gamma_bins`` in the narrow-cone model."""
        return self.facing_bins if self.facing_bins > 0 else self.gamma_bins


class Physics(NamedTuple):
    """The fixed constants of the forward model (one set for every room), read by kernels."""

    eps: float  # share of echoes that are spurious (uniform over the range)
    eps_drop: float  # share of answers lost (no echo in spite of a surface)
    w_mp: float  # probability of a multipath echo when nothing answered directly
    tau: float  # how much an occupied cell blocks the sound behind it
    sigma0: float  # range noise at 0 m, metres (a cell is added to it)
    sigma_rel: float  # range noise growth, metres per metre
    side: float  # the cone is widened to this many times its half-angle (side lobes)
    side_answer: float  # answer of a cell beyond the beam's half-angle, relative to within
    cell_noise: float  # the cell's share of the range noise, in cells (quantisation)
    range_per_cell: bool  # range likelihood at each cell's own distance (else its bin's centre)
    redundancy: int  # REDUNDANCY code: how the readings of one pose's group count per cell
    redundancy_causes: bool  # the group's causes are reduced too (else only its passes)
    redundancy_power: float  # "mean": a group's sum over n readings is divided by n ** this
    redundancy_nominal: bool  # only the nominal cone's readings are grouped
    redundancy_silent: bool  # only no-echo readings are grouped


@dataclass(frozen=True, slots=True, kw_only=True)
class ForwardOptions:
    """Settings of :func:`respgrid.forward_map` (defaults: the values ``docs/forward-map.md``
    reports, fitted once on seeds >= 1000 and kept for every room).

    Parameters
    ----------
    orientations : int
        ``K``, normal directions of a specular surface over ``[0, pi)``, 8..90. Default 36
        (5 degrees).
    max_iterations : int
        Cap on EM iterations, >= 1. Default 20.
    tolerance : float
        Stopping rule: stop when no observed cell's p(occupied) moved by more than this in one
        iteration, in (0, 1). Default 0.02.
    gain_tolerance : float
        Stopping rule: stop when the log's log-likelihood gained by the last iteration is at
        most this many nats per reading, >= 0 (0: off). Default 0.2: on seeds >= 1000 the
        maps stop improving (and the walls start to thin) after the iteration at which the
        gain falls below it (docs/forward-map.md, 2 and 5).
    damping : float
        Share of the new posterior taken each iteration, in (0, 1]. Default 0.5.
    prior : float
        A priori p(occupied) of a cell that readings reached, in (0, 1). Default 0.5: a
        reached cell with no net evidence is left at "unknown", not occupied (0.6 scored
        higher in the narrow-cone model but keeps every unexplained cell occupied; 0.45 scored
        lower with the visibility model: docs/forward-map.md, 5).
    omni_prior : float
        A priori share of occupied cells that are omni (corners, edges), in (0, 1). Default 0.1.
    smoothness : float
        Share of a cell's orientation prior that follows its occupied neighbours (surfaces
        are continuous), in [0, 1). Default 0 (off: it did not help on seeds >= 1000).
    continuity : float
        Weight ``beta`` (nats) of the surface-continuity prior
        (:func:`continuity_log_prior`): a surface of normal bin ``k`` is more likely where its
        neighbours along the surface are occupied, and less where its neighbours along the
        normal are (a wall is a thin line). >= 0; 0 is off. Default 2.0 (chosen with the
        rank fusion on seeds 1000-1004 of paper-lab and mirror-hallway at 31, 44, 55 dB,
        against 1.0, 1.5, 3.0 and 4.0; 1.0 in the fourth to sixth versions, 0.5 in the third:
        docs/forward-map.md, 5).
    initial_critical_angle : float
        Radians; the EM's starting value of ``gamma``. Default 15 degrees.
    fit_answer : bool
        Estimate the critical angle ``gamma`` and the reflectivity ``rho_hi`` from the log
        (EM). Default True.
    eps, eps_cause, eps_drop, w_mp, tau, sigma0, sigma_rel : float
        The fixed constants of the model (:class:`Physics`; ``eps_cause``: the "answer" of a
        free cell, the floor of the M-step's ratio).
    side, side_answer : float
        Side lobes of the narrow-cone model: the cone is widened to ``side`` times its
        half-angle, where cells answer ``side_answer`` times as often. Default 1.0 (off;
        docs/forward-map.md, 5).
    visibility : bool
        The visibility model (default True): a smooth surface answers a reading when its
        normal faces the sensor (within ``facing``) and it lies within the visibility angle
        ``gamma`` of the beam axis, inside the beam's nominal cone or not (the echo of a
        wall comes from the foot of its normal); ``gamma`` is fitted from the log. False:
        the narrow-cone model, where every answer comes from the nominal cone and ``gamma``
        is a critical angle of incidence there.
    facing : float
        Radians; how far a surface's normal may be from the ray and still answer in the
        visibility model, in orientation bins ``f = round(facing / (pi / K))`` (at least
        one): the normal bins within ``f - 1`` of the ray's bearing bin. Default 15 degrees
        (f = 3: the ray's bin and two either side, 5 bins of 5 degrees).
    sweeps : bool
        Estimate the visibility angle ``gamma`` from the log's regions of constant range
        (:func:`sweep_visibility`) where it has enough of them (a rotating sonar's sweeps),
        and keep it; the EM then fits the reflectivity only. Default True. Without such
        sweeps (or False) ``gamma`` starts at ``initial_critical_angle`` and the EM fits it.
    range_per_cell : bool
        The range likelihood of an answer at each cell's own distance from the sensor (default
        True); False: at the centre of its one-cell range bin, as the first three versions.
        Occlusion and the order of the echoes stay by range bin.
    cell_noise : float
        The cell's share of the range noise ``sigma(r) = sqrt((cell_noise res)^2 + (sigma0 +
        sigma_rel r)^2)``, in [0, 2]. Default 0.5 (the position of a surface inside its cell;
        chosen on seeds 1000-1004 with 0.3, 0.7 and 1.0: docs/forward-map.md, 5); the first
        three versions took a whole cell (1.0) to cover the bin-centre rounding.
    redundancy : str
        How the readings of one group (consecutive readings from within 5 cm of the
        group's first position: a sweep) count as evidence of a cell they reach:
        ``"independent"`` (each on its own, the sum), ``"mean"`` (the group's sum over its
        ``n`` readings that reach the cell divided by ``n ** redundancy_power``) or
        ``"max"`` (the largest). Readings of one sweep that pass a wall obliquely do so for
        one reason (the wall turns their sound away): counted on their own they erode walls
        seen head-on from few places (Konolige's redundant readings, MURIEL 1997).
    redundancy_scope : str
        Which surfaces the grouped passes are counted for: ``"all"``, or ``"lo"`` (those
        that answer the ray with ``rho_lo``: turned away; a facing surface, which would
        have answered each reading, and omni pay every reading's pass).
    redundancy_nominal : bool
        Group only the readings whose nominal cone holds the cell (beyond it, within the
        visibility angle, each reading on its own). Default False.
    redundancy_silent : bool
        Group only no-echo readings. Default False.
    redundancy_causes : bool
        Reduce the group's causes too (else every reading's cause counts). Default False.
    redundancy_power : float
        The exponent of ``"mean"``, in [0, 1]. Default 1 (the mean).
    answer_falloff : bool
        The answer rate of a facing surface within ``gamma`` falls with the off-axis angle
        ``theta``, ``rho_hi exp(-falloff theta^2)`` (at least ``rho_lo``), both fitted by
        the EM's M-step (:func:`fit_falloff`); False (default): one rate ``rho_hi``.
    sweep_scale : float
        The factor on the sweeps' 95th percentile of their regions' widths that gives
        ``gamma`` (:func:`sweep_visibility`), in (0, 2]. Default 0.8.
    start, start_directions : str, int
        The response grid the EM starts from: its fusion rule (``"bayes"``,
        ``"dempster-shafer"``, ``"winner-take-all"``) and directions (1, 8 or 16). Default
        Dempster-Shafer with n = 16 (on seeds >= 1000 it started the EM better than Bayes
        n = 8 at every margin: docs/forward-map.md, 5).
    poses : bool
        Correct the sensor poses of each sweep (a rotating head's full turn from one place)
        before mapping, by the sweep pose graph of :mod:`respgrid.forward.poses`: the walls'
        regions of constant range matched across sweeps, odometry between them. A log
        without such sweeps, or whose correction fails the graph's likelihood-ratio test, is
        mapped at its poses. Default True (fifth version; on seeds 1000-1004 it gains 0.035
        top-K F1 on the mean of the six drifting cells of paper-lab and mirror-hallway and
        leaves the perfect-odometry logs, the office's included, as they were but one:
        docs/forward-map.md, 5).
    pose_graph : int
        The pose graph's version: 2 (default) caps the matching gate's drift term and lets
        the heading noise grow with the robot's turn; 1 is the fourth version's graph (it
        moved the sweeps of the office's perfect-odometry log by 54 cm). Files written
        before the option existed load with 1.
    pose_choice : str
        Which poses the map is built at when the graph corrects them: ``"test"`` (default)
        the graph's likelihood-ratio test decides (:func:`correct_sweep_poses`);
        ``"likelihood"`` the forward model decides: the EM is run at the logged poses and at
        the graph's correction (its test left out), and the corrected poses are kept when
        their log-likelihood of the readings, after as many iterations as both EMs ran,
        exceeds the logged poses' by more than ``pose_penalty`` times the gain a fit of the
        graph to noise would make (one extra EM); ``"rejected"`` the same, only for the logs
        whose correction the test rejected; ``"held-out"`` the forward model decides by
        readings held out of the map: the EM is run on the odd sweeps' readings and scores
        the even sweeps' (one E-step under its map and fitted answer model), and the other
        way round, at either pose set, and the corrected poses are kept when their held-out
        log-likelihood exceeds the logged poses' by more than ``pose_penalty`` times the
        noise gain (four EMs on half the log, then the winner's). Files written before the
        option existed load with ``"test"``. Measured on seeds 1000-1004 and not shipped: the
        log-likelihood prefers smeared maps and is noisy at the scale of a correction
        (docs/forward-map.md, 5, the seventh version; the held-out judge: "A fairer judge,
        measured").
    pose_penalty : float
        The corrected poses' handicap in nats per nat of the graph's noise gain (the
        graph's test counts its free parameters so), >= 0. Default 0.
    fuse, fuse_directions, fuse_weight : str, int, float
        After the EM, the observed cells are re-ranked with a response grid over the same
        readings at the same poses (its fusion rule and directions; ``"none"``: the EM's
        posterior as it is) by the score ``(1 - w) rank(posterior) + w rank(grid)`` and take
        the posterior's values in that order (:mod:`respgrid.forward.fuse`; the posterior
        stays available as :meth:`ForwardMap.posterior`). Default winner-take-all, n = 1,
        ``w`` = 0.4 (sixth version, fitted on seeds 1000-1009 of paper-lab and the mirror
        hallway: docs/forward-map.md, 5). Files written before the option existed load with
        ``"none"``.
    """

    orientations: int = 36
    max_iterations: int = 20
    tolerance: float = 0.02
    gain_tolerance: float = 0.2
    damping: float = 0.5
    prior: float = 0.5
    omni_prior: float = 0.1
    smoothness: float = 0.0
    continuity: float = 2.0
    initial_critical_angle: float = math.radians(15.0)
    fit_answer: bool = True
    eps: float = 0.05
    eps_cause: float = 0.01
    eps_drop: float = 0.05
    w_mp: float = 0.5
    tau: float = 0.95
    sigma0: float = 0.01
    sigma_rel: float = 0.01
    side: float = 1.0
    side_answer: float = 0.3
    visibility: bool = True
    facing: float = math.radians(15.0)
    sweeps: bool = True
    start: str = "dempster-shafer"
    start_directions: int = 16
    redundancy: str = "independent"
    redundancy_causes: bool = False
    redundancy_power: float = 1.0
    redundancy_scope: str = "all"
    redundancy_nominal: bool = False
    redundancy_silent: bool = False
    answer_falloff: bool = False
    sweep_scale: float = 0.8
    range_per_cell: bool = True
    cell_noise: float = 0.5
    poses: bool = True
    pose_graph: int = 2
    pose_choice: str = "test"
    pose_penalty: float = 0.0
    fuse: str = "winner-take-all"
    fuse_directions: int = 1
    fuse_weight: float = 0.4

    def __post_init__(self) -> None:
        if isinstance(self.orientations, bool) or not 8 <= int(self.orientations) <= 90:
            raise ConfigError(
                f"orientations must be an integer in 8..90 (got {self.orientations!r})"
            )
        if isinstance(self.max_iterations, bool) or int(self.max_iterations) < 1:
            raise ConfigError(
                f"max_iterations must be an integer >= 1 (got {self.max_iterations!r})"
            )
        for name in (
            "tolerance",
            "prior",
            "omni_prior",
            "eps",
            "eps_cause",
            "eps_drop",
            "w_mp",
            "tau",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 < value < 1.0):
                raise ConfigError(f"{name} must be in (0, 1) (got {value!r})")
        if not (isinstance(self.gain_tolerance, int | float) and self.gain_tolerance >= 0.0):
            raise ConfigError(f"gain_tolerance must be >= 0 (got {self.gain_tolerance!r})")
        if not (isinstance(self.smoothness, int | float) and 0.0 <= self.smoothness < 1.0):
            raise ConfigError(f"smoothness must be in [0, 1) (got {self.smoothness!r})")
        if not (
            isinstance(self.continuity, int | float)
            and math.isfinite(self.continuity)
            and self.continuity >= 0.0
        ):
            raise ConfigError(f"continuity must be a finite value >= 0 (got {self.continuity!r})")
        if not (isinstance(self.damping, int | float) and 0.0 < self.damping <= 1.0):
            raise ConfigError(f"damping must be in (0, 1] (got {self.damping!r})")
        if not 0.0 < self.initial_critical_angle < math.pi / 2:
            raise ConfigError(
                "initial_critical_angle must be in (0, pi/2) rad "
                f"(got {self.initial_critical_angle})"
            )
        if not (math.isfinite(self.side) and 1.0 <= self.side <= 4.0):
            raise ConfigError(f"side must be in [1, 4] (got {self.side!r})")
        if not 0.0 < self.side_answer <= 1.0:
            raise ConfigError(f"side_answer must be in (0, 1] (got {self.side_answer!r})")
        if self.start not in _START_METHODS:
            raise ConfigError(
                f"start must be one of {', '.join(_START_METHODS)} (got {self.start!r})"
            )
        if isinstance(self.start_directions, bool) or self.start_directions not in (1, 8, 16):
            raise ConfigError(
                f"start_directions must be 1, 8 or 16 (got {self.start_directions!r})"
            )
        if self.fuse != "none" and self.fuse not in _START_METHODS:
            raise ConfigError(
                f"fuse must be none or one of {', '.join(_START_METHODS)} (got {self.fuse!r})"
            )
        if isinstance(self.fuse_directions, bool) or self.fuse_directions not in (1, 8, 16):
            raise ConfigError(f"fuse_directions must be 1, 8 or 16 (got {self.fuse_directions!r})")
        if not (
            isinstance(self.fuse_weight, int | float)
            and not isinstance(self.fuse_weight, bool)
            and 0.0 <= self.fuse_weight <= 1.0
        ):
            raise ConfigError(f"fuse_weight must be in [0, 1] (got {self.fuse_weight!r})")
        if self.redundancy not in REDUNDANCY:
            raise ConfigError(
                f"redundancy must be one of {', '.join(REDUNDANCY)} (got {self.redundancy!r})"
            )
        if not isinstance(self.redundancy_causes, bool):
            raise ConfigError(
                f"redundancy_causes must be True or False (got {self.redundancy_causes!r})"
            )
        if not (
            isinstance(self.redundancy_power, int | float) and 0.0 <= self.redundancy_power <= 1.0
        ):
            raise ConfigError(f"redundancy_power must be in [0, 1] (got {self.redundancy_power!r})")
        if self.redundancy_scope not in ("all", "lo"):
            raise ConfigError(f"redundancy_scope must be all or lo (got {self.redundancy_scope!r})")
        if not (isinstance(self.sweep_scale, int | float) and 0.0 < self.sweep_scale <= 2.0):
            raise ConfigError(f"sweep_scale must be in (0, 2] (got {self.sweep_scale!r})")
        if not isinstance(self.redundancy_nominal, bool):
            raise ConfigError(
                f"redundancy_nominal must be True or False (got {self.redundancy_nominal!r})"
            )
        if not isinstance(self.redundancy_silent, bool):
            raise ConfigError(
                f"redundancy_silent must be True or False (got {self.redundancy_silent!r})"
            )
        if not isinstance(self.answer_falloff, bool):
            raise ConfigError(f"answer_falloff must be True or False (got {self.answer_falloff!r})")
        if not isinstance(self.sweeps, bool):
            raise ConfigError(f"sweeps must be True or False (got {self.sweeps!r})")
        if not isinstance(self.poses, bool):
            raise ConfigError(f"poses must be True or False (got {self.poses!r})")
        if isinstance(self.pose_graph, bool) or self.pose_graph not in (1, 2):
            raise ConfigError(f"pose_graph must be 1 or 2 (got {self.pose_graph!r})")
        if self.pose_choice not in ("test", "likelihood", "rejected", "held-out"):
            raise ConfigError(
                "pose_choice must be 'test', 'likelihood', 'rejected' or 'held-out' "
                f"(got {self.pose_choice!r})"
            )
        if not (
            isinstance(self.pose_penalty, int | float)
            and not isinstance(self.pose_penalty, bool)
            and math.isfinite(self.pose_penalty)
            and self.pose_penalty >= 0.0
        ):
            raise ConfigError(
                f"pose_penalty must be a finite number >= 0 (got {self.pose_penalty!r})"
            )
        if not isinstance(self.visibility, bool):
            raise ConfigError(f"visibility must be True or False (got {self.visibility!r})")
        if not (isinstance(self.facing, int | float) and 0.0 < self.facing < math.pi / 4):
            raise ConfigError(f"facing must be in (0, pi/4) rad (got {self.facing!r})")
        if not isinstance(self.range_per_cell, bool):
            raise ConfigError(f"range_per_cell must be True or False (got {self.range_per_cell!r})")
        if not (
            isinstance(self.cell_noise, int | float)
            and math.isfinite(self.cell_noise)
            and 0.0 <= self.cell_noise <= 2.0
        ):
            raise ConfigError(f"cell_noise must be in [0, 2] (got {self.cell_noise!r})")
        for name in ("sigma0", "sigma_rel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{name} must be a finite value >= 0 (got {value!r})")

    def physics(self) -> Physics:
        """The kernels' constants."""
        return Physics(
            eps=self.eps,
            eps_drop=self.eps_drop,
            w_mp=self.w_mp,
            tau=self.tau,
            sigma0=self.sigma0,
            sigma_rel=self.sigma_rel,
            side=self.side,
            side_answer=self.side_answer,
            cell_noise=self.cell_noise,
            range_per_cell=self.range_per_cell,
            redundancy=REDUNDANCY[self.redundancy],
            redundancy_causes=self.redundancy_causes,
            redundancy_power=float(self.redundancy_power),
            redundancy_nominal=self.redundancy_nominal,
            redundancy_silent=self.redundancy_silent,
        )

    def initial_answer(self) -> AnswerModel:
        """The answer model EM starts from."""
        k = int(self.orientations)
        return AnswerModel(
            gamma_bins=max(1, round(self.initial_critical_angle / (math.pi / k))),
            rho_hi=0.8,
            rho_lo=0.05,
            rho_omni=0.3,
            facing_bins=self.facing_bins() if self.visibility else 0,
        )

    def facing_bins(self) -> int:
        """``facing`` in orientation bins (at least 1: the normal's own bin)."""
        return max(1, round(self.facing / (math.pi / int(self.orientations))))


def _neighbour(angle: float) -> tuple[int, int]:
    """The 8-neighbour ``(d_row, d_col)`` nearest the direction ``angle`` (rad, map frame)."""
    return round(math.sin(angle)), round(math.cos(angle))


def continuity_log_prior(
    p: NDArray[np.float64], orientations: int, weight: float
) -> NDArray[np.float64]:
    """The surface-continuity prior of a specular surface, per normal bin: log factors
    ``(K, rows, cols)`` on its prior.

    A smooth surface continues along its tangent and is one cell thick along its normal. With
    ``nu_k = (k + 1/2) pi / K`` the normal of bin ``k``, ``t_1, t_2`` the two 8-neighbours
    nearest the tangent directions ``nu_k +- pi/2`` and ``n_1, n_2`` those nearest ``nu_k`` and
    ``nu_k + pi``, a cell's log prior of "surface of normal bin ``k``" gains

        ``beta (p_t1 + p_t2 - p_n1 - p_n2)``;

    cells beyond the grid count as unknown (``p = 1/2``). The EM takes ``p`` from the current
    map (a mean-field step of a pairwise prior: each cell against its neighbours'
    posteriors).

    Parameters
    ----------
    p : array, shape (rows, cols)
        The current p(occupied).
    orientations : int
        ``K``.
    weight : float
        ``beta`` (nats), >= 0.

    Examples
    --------
    >>> p = np.zeros((5, 5)); p[2, :] = 1.0  # a wall along x through the middle row
    >>> bonus = continuity_log_prior(p, 4, 0.5)
    >>> float(bonus[1, 2, 2]), float(bonus[1, 1, 2])  # normal bin 1 (67.5 deg): on, beside it
    (1.0, -0.5)
    """
    rows, cols = p.shape
    w = np.pad(p - 0.5, 1)  # the 1/2s cancel inside the grid; beyond it, unknown
    shifted: dict[tuple[int, int], NDArray[np.float64]] = {}

    def at(offset: tuple[int, int]) -> NDArray[np.float64]:
        if offset not in shifted:
            dr, dc = offset
            shifted[offset] = w[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
        return shifted[offset]

    out = np.empty((orientations, rows, cols))
    for k in range(orientations):
        nu = (k + 0.5) * math.pi / orientations
        along = at(_neighbour(nu + math.pi / 2)) + at(_neighbour(nu - math.pi / 2))
        across = at(_neighbour(nu)) + at(_neighbour(nu + math.pi))
        out[k] = weight * (along - across)
    return out


# Regions of constant range (sweep_visibility): consecutive readings whose ranges differ by
# less than this (m), from sensor positions less than _RCD_MOVE apart (m), bearings less than
# _RCD_TURN and more than _RCD_SWEEP apart (rad: the sensor sweeps); at least _RCD_MIN
# regions or no estimate; the estimate is the _RCD_QUANTILE of their angular widths, times
# _RCD_SCALE (chosen on seeds >= 1000 of paper-lab and mirror-hallway at 31, 44, 55 dB:
# docs/forward-map.md, 3).
_RCD_RANGE = 0.02
_RCD_MOVE = 0.05
_RCD_TURN = 0.3
_RCD_SWEEP = math.radians(1.0)
_RCD_MIN = 30
_RCD_QUANTILE = 95.0
_RCD_SCALE = 0.8


def sweep_visibility(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    theta: NDArray[np.float64],
    r: NDArray[np.float64],
    max_range: float,
    scale: float = _RCD_SCALE,
) -> float | None:
    """The visibility angle of smooth surfaces, from the log's regions of constant range.

    A rotating sonar sweeping past a smooth wall measures the same range (the wall's
    perpendicular distance, the echo of the foot of its normal) for as long as the normal
    is within the visibility angle of the beam axis (Leonard and Durrant-Whyte's regions of
    constant depth): such a region is ``2 gamma`` wide. A region here is a run of at least
    two consecutive readings (in log order) with echoes below ``max_range``, ranges within
    2 cm of the previous one, from positions within 5 cm, bearings 1 degree to 0.3 rad
    apart (a sweep: a fixed sonar on a driving robot makes no regions); the
    estimate is 0.8 times the 95th percentile of the regions' angular widths (the sensor
    moves and the range is noisy, so most regions are cut short of ``2 gamma``; the factor
    0.8 mapped best on the training seeds), clipped to 5..60 degrees.

    Returns None with fewer than 30 regions (a log without sweeps).

    Examples
    --------
    >>> th = np.tile(np.radians([0.0, 7.5, 15.0, 22.5, 90.0, 180.0]), 40)
    >>> r = np.tile([2.0, 2.0, 2.0, 2.005, 3.0, 4.0], 40)
    >>> xy = np.zeros(th.size)
    >>> round(math.degrees(sweep_visibility(xy, xy, th, r, 10.0)), 1)
    18.0
    """
    if r.size < 2:
        return None
    with np.errstate(invalid="ignore"):
        echo = np.isfinite(r) & (r < max_range)
        turn = np.abs((np.diff(theta) + math.pi) % (2.0 * math.pi) - math.pi)
        same = (
            echo[1:]
            & echo[:-1]
            & (np.abs(np.diff(r)) < _RCD_RANGE)
            & (np.hypot(np.diff(x), np.diff(y)) < _RCD_MOVE)
            & (turn < _RCD_TURN)
            & (turn > _RCD_SWEEP)
        )
    widths: list[float] = []
    run = 0.0
    for step, joined in zip(turn, same, strict=True):
        if joined:
            run += float(step)
        elif run > 0.0:
            widths.append(run)
            run = 0.0
    if run > 0.0:
        widths.append(run)
    if len(widths) < _RCD_MIN:
        return None
    angle = scale * float(np.percentile(widths, _RCD_QUANTILE))
    return min(max(angle, math.radians(5.0)), math.radians(60.0))


@numba.njit(cache=True, nogil=True)
def incidence_bins(m: int, k: int, orientations: int) -> int:
    """Circular distance between bearing bin ``m`` and normal bin ``k`` (both over ``[0, pi)``)."""
    d = abs(m - k) % orientations
    return min(d, orientations - d)


@numba.njit(cache=True, nogil=True)
def facing_rate(answer: AnswerModel, off: int, orientations: int) -> float:
    """The answer rate of a facing surface ``off`` orientation bins off the beam axis
    (within ``gamma``): ``rho_hi exp(-falloff theta^2)`` at the bin's centre angle
    ``theta``, at least ``rho_lo``."""
    if answer.falloff <= 0.0:
        return answer.rho_hi
    theta = (off + 0.5) * (math.pi / orientations)
    return max(answer.rho_hi * math.exp(-answer.falloff * theta * theta), answer.rho_lo)


# The falloffs (per rad^2) and axis rates the M-step tries (fit_falloff).
_FALLOFFS = np.arange(0.0, 20.01, 0.25)
_AXIS_RATES = np.arange(0.30, 0.801, 0.01)


def fit_falloff(
    answered: NDArray[np.float64], exposed: NDArray[np.float64], answer: AnswerModel, k: int
) -> tuple[float, float]:
    """The M-step of the facing surfaces' answer rate by off-axis angle: ``(rho_hi,
    falloff)`` of :func:`facing_rate` maximising the binomial likelihood of the expected
    answers and exposures per off-axis bin within ``gamma`` (``answered``, ``exposed``:
    one value per bin from 0)."""
    g = min(answer.gamma_bins, answered.shape[0])
    theta = (np.arange(g) + 0.5) * (math.pi / k)
    a, e = answered[:g], exposed[:g]
    missed = np.maximum(e - a, 0.0)
    rates = _AXIS_RATES[:, None, None] * np.exp(-_FALLOFFS[None, :, None] * theta**2)
    rates = np.clip(rates, max(answer.rho_lo, _RATE_MIN), _RATE_MAX)
    ll = (a * np.log(rates) + missed * np.log1p(-rates)).sum(axis=2)
    i, j = np.unravel_index(int(np.argmax(ll)), ll.shape)
    return float(_AXIS_RATES[i]), float(_FALLOFFS[j])


def fit_answer_model(
    answered: NDArray[np.float64],
    exposed: NDArray[np.float64],
    omni: tuple[float, float],
    orientations: int,
) -> AnswerModel:
    """The M-step of the answer model: the step function of incidence that best explains the
    expected answers of the map's occupied cells.

    Parameters
    ----------
    answered, exposed : arrays, shape (orientations // 2 + 1,)
        Per incidence (in orientation bins): expected answers and expected times reached, of
        cells whose most likely state is a specular surface of that incidence to the ray.
    omni : (answered, exposed)
        The same sums over the omni cells.
    orientations : int
        ``K``.

    Returns
    -------
    AnswerModel
        ``gamma_bins`` and ``rho_hi``, ``rho_lo`` maximising the binomial likelihood of the
        counts (``gamma`` between 5 and 60 degrees), ``rho_omni`` their ratio; rates in
        [0.01, 0.8].

    Examples
    --------
    >>> ans = np.array([8.0, 8.0, 8.0, 0.5, 0.5, 0.5, 0.5])
    >>> exp = np.full(7, 10.0)
    >>> fit_answer_model(ans, exp, (3.0, 10.0), 12).gamma_bins
    3
    """
    step = math.pi / orientations
    lo_bins = max(1, math.ceil(math.radians(5.0) / step - 1e-9))
    hi_bins = max(lo_bins, math.floor(math.radians(60.0) / step + 1e-9))
    best: tuple[float, int, float, float] | None = None
    for g in range(lo_bins, hi_bins + 1):
        a_hi, e_hi = float(answered[:g].sum()), float(exposed[:g].sum())
        a_lo, e_lo = float(answered[g:].sum()), float(exposed[g:].sum())
        r_hi = _rate(a_hi, e_hi, 0.8)
        r_lo = min(_rate(a_lo, e_lo, 0.05), r_hi)
        ll = _binomial(a_hi, e_hi, r_hi) + _binomial(a_lo, e_lo, r_lo)
        if best is None or ll > best[0] + 1e-12:
            best = (ll, g, r_hi, r_lo)
    assert best is not None
    _, g, r_hi, r_lo = best
    return AnswerModel(
        gamma_bins=g, rho_hi=r_hi, rho_lo=r_lo, rho_omni=_rate(omni[0], omni[1], 0.3)
    )


# Answer rates stay in [0.01, 0.8]: a surface that answered every time so far still may not
# next time (a pass then costs at most log(1 - 0.8) = -1.6, never an infinite penalty).
_RATE_MIN, _RATE_MAX = 0.01, 0.8


def _rate(answered: float, exposed: float, default: float) -> float:
    if exposed <= 1e-9:
        return default
    return min(max(answered / exposed, _RATE_MIN), _RATE_MAX)


def _binomial(answered: float, exposed: float, rate: float) -> float:
    missed = max(exposed - answered, 0.0)
    return answered * math.log(rate) + missed * math.log1p(-rate)


@dataclass(frozen=True, slots=True, kw_only=True)
class FitReport:
    """What the inference did and what it estimated from the log.

    ``iterations``: EM iterations run; ``converged``: the stopping rule held (else the cap);
    ``log_likelihood``: the log's log-likelihood under the map of each iteration's E-step;
    ``critical_angle`` (rad) and the answer rates ``rho_hi`` (within it), ``rho_lo`` (beyond
    it) and ``rho_omni``: the answer model fitted from the log; ``falloff`` (per rad^2): how
    the facing surfaces' rate falls with the off-axis angle (0: one rate); ``pose_landmarks``:
    the walls and corners the sweep pose graph matched across sweeps (0: poses not corrected),
    ``pose_shift`` (m) and ``pose_turn`` (rad): its largest correction of a sweep;
    ``pose_kept``: whether the correction passed the graph's likelihood-ratio test (if not,
    the log was mapped at its poses, shift and turn 0), ``pose_gain``: how much it explained
    (half a chi-square) and ``pose_noise``: what a fit to noise alone would, on average;
    ``pose_chosen_by``: ``"test"`` (the graph's test chose the poses) or ``"likelihood"``
    (the forward model did: ``pose_loglik_logged`` and ``pose_loglik_corrected`` are the
    log-likelihood per reading at either, nats, of the E-step of iteration
    ``pose_loglik_iteration``, the last both EMs ran; ``pose_kept`` then says the corrected
    poses won; or ``"held-out"``: the same figures are the held-out readings' per reading,
    iteration 0); ``pose_test_kept``: what the graph's own test said;
    ``fused``: the response grid the posterior was re-ranked with (``"winner-take-all n=1"``;
    empty: not fused), ``fuse_weight`` its share and ``fuse_moved`` the observed cells whose
    value the re-ranking changed.
    """

    iterations: int
    converged: bool
    log_likelihood: tuple[float, ...]
    critical_angle: float
    rho_hi: float
    rho_lo: float
    rho_omni: float
    critical_angle_from: str = "em"
    falloff: float = 0.0
    pose_landmarks: int = 0
    pose_shift: float = 0.0
    pose_turn: float = 0.0
    pose_kept: bool = True
    pose_gain: float = 0.0
    pose_noise: float = 0.0
    pose_chosen_by: str = "test"
    pose_test_kept: bool = True
    pose_loglik_logged: float = 0.0
    pose_loglik_corrected: float = 0.0
    pose_loglik_iteration: int = 0
    fused: str = ""
    fuse_weight: float = 0.0
    fuse_moved: int = 0

    def lines(self) -> list[str]:
        """A short human summary."""
        state = "converged" if self.converged else "stopped at the cap"
        source = {"em": "EM", "sweeps": "constant-range sweeps"}.get(
            self.critical_angle_from, self.critical_angle_from
        )
        out = [
            f"iterations {self.iterations} ({state})",
            f"fitted     critical angle {math.degrees(self.critical_angle):.1f} deg ({source}), "
            f"answer rates {self.rho_hi:.2f} within, {self.rho_lo:.3f} beyond, "
            f"{self.rho_omni:.2f} omni",
        ]
        if self.falloff > 0.0:
            out[1] += f", falling off axis by exp(-{self.falloff:.2f} theta^2)"
        if self.pose_chosen_by in ("likelihood", "held-out"):
            test = "kept" if self.pose_test_kept else "rejected"
            judge = (
                "held-out log-likelihood per reading, odd and even sweeps in turn"
                if self.pose_chosen_by == "held-out"
                else f"log-likelihood per reading at iteration {self.pose_loglik_iteration}"
            )
            out.append(
                f"poses      {'corrected' if self.pose_kept else 'as logged'}: chosen by the "
                f"forward model ({judge}: {self.pose_loglik_logged:.4f} as logged, "
                f"{self.pose_loglik_corrected:.4f} corrected from {self.pose_landmarks} walls "
                f"and corners; the graph's test {test} the correction)"
            )
            if self.pose_kept:
                out[-1] += (
                    f", largest shift {100 * self.pose_shift:.1f} cm, "
                    f"{math.degrees(self.pose_turn):.2f} deg"
                )
        elif self.pose_landmarks and not self.pose_kept:
            out.append(
                f"poses      as logged: the correction from {self.pose_landmarks} walls and "
                f"corners explained no more than noise would (gain {self.pose_gain:.1f}, "
                f"noise {self.pose_noise:.1f} on average)"
            )
        elif self.pose_landmarks:
            out.append(
                f"poses      corrected from {self.pose_landmarks} walls and corners seen from "
                f"two sweeps or more (largest shift {100 * self.pose_shift:.1f} cm, "
                f"{math.degrees(self.pose_turn):.2f} deg)"
            )
        if self.fused:
            out.append(
                f"fused      ranked with {self.fused} (weight {self.fuse_weight:.2f}): "
                f"{self.fuse_moved} cells changed value"
            )
        return out
