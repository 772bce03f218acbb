"""The result of a lens design: one prism per pixel (paper §3-§4).

:class:`LensDesign` holds per-pixel arrays of shape ``(H, W)``: the targets, the designed
prisms after the relaxation (position, width, angle) and what they produce (intensity,
disparity, parallax) with the errors of Eqs. 10-11. It is what the geometry stage turns
into row outlines and what ``lens.json`` records.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .parameters import DesignParameters

__all__ = ["LensDesign", "RelaxationHistory"]


@dataclass(frozen=True)
class RelaxationHistory:
    """Per-iteration record of the relaxation, summed or averaged over all rows.

    Rows that finished early keep contributing their final state, so every array has
    length ``n_iterations + 1`` (entry 0 is the initial state, before any move).

    Attributes
    ----------
    overlaps : ndarray of shape (K,), int
        Number of overlapping pairs of neighbouring prisms.
    intensity_error_mean : ndarray of shape (K,)
        Mean of |e_i^l| (Eq. 10) over active pixels.
    disparity_error_mean : ndarray of shape (K,)
        Mean of |e_d^l| (Eq. 11) over active pixels.
    rows_iterations : ndarray of shape (H,), int
        Iterations each row needed.
    forced_rows : int
        Rows whose overlaps were left after ``max_iterations`` and resolved by scaling alone.
    """

    overlaps: np.ndarray
    intensity_error_mean: np.ndarray
    disparity_error_mean: np.ndarray
    rows_iterations: np.ndarray
    forced_rows: int = 0


@dataclass(frozen=True)
class LensDesign:
    """A designed lens: one prism per pixel of an ``(H, W)`` image.

    All lengths in metres, angles in radians. Inactive pixels (target intensity 0) have
    no prism: width 0, NaN angle and position.

    Attributes
    ----------
    params : DesignParameters
        Everything the design used.
    n_cyan, n_red, n_mean : float
        Refractive index at λ_cyan, λ_red and λ_∅.
    pixel_x : ndarray of shape (W,)
        x of the pixel columns' centres on the screen.
    pixel_y : ndarray of shape (H,)
        y of the pixel rows' centres (= y of the lens rows' centres).
    target_intensity : ndarray of shape (H, W)
        I(u, v) in [0, 1].
    target_disparity : ndarray of shape (H, W)
        D(u, v), metres on the screen (Eq. 3 sign convention; see :mod:`optics`). In
        ``parallax`` mode, the disparity that the target parallax's angles give.
    target_parallax : ndarray of shape (H, W)
        Target parallax motion per unit change of screen distance (dimensionless). In
        ``anaglyph`` mode, the parallax that the target disparity's angles give.
    active : ndarray of shape (H, W), bool
        Pixels that get a prism.
    alpha : ndarray of shape (H, W)
        Signed facet angle α after relaxation.
    prism_x : ndarray of shape (H, W)
        x of the centre of the prism's facet.
    prism_width : ndarray of shape (H, W)
        Horizontal width w_p of the facet.
    designed_intensity : ndarray of shape (H, W)
        I_o(u, v) = w_p c_t / (S p_s) (Eq. 7), comparable with ``target_intensity``.
    designed_disparity : ndarray of shape (H, W)
        D_o(u, v), metres (Eqs. 1-4 at the facet centre's height).
    designed_parallax : ndarray of shape (H, W)
        Parallax motion per unit screen distance of the designed prism.
    intensity_error : ndarray of shape (H, W)
        e_i^l = 1 - I_o/I (Eq. 10); 0 where inactive.
    disparity_error : ndarray of shape (H, W)
        e_d^l = (D_o - D)/max|D| (Eq. 11 as corrected; in parallax mode computed on the
        parallax motion); 0 where inactive.
    initial_prism_x, initial_prism_width, initial_alpha : ndarray of shape (H, W)
        The prisms before relaxation (Eqs. 4, 5, 7).
    history : RelaxationHistory
        Overlaps and errors per iteration.
    disparity_scale : dict
        How the input's second image was mapped onto physical targets (input range,
        physical range, screen depth, whether it was rescaled).
    landing_x : ndarray of shape (H, W) or None
        Where each prism's mean centre ray is aimed on the screen (m): ``None`` for the
        pixel centres (the paper's design); a traced refinement's per-prism aim points
        otherwise (:mod:`anaglyph_caustics.refine`). The relaxation's offsets Δx (Eq. 5)
        and the geometry's angles are solved for it.
    """

    params: DesignParameters
    n_cyan: float
    n_red: float
    n_mean: float
    pixel_x: np.ndarray
    pixel_y: np.ndarray
    target_intensity: np.ndarray
    target_disparity: np.ndarray
    target_parallax: np.ndarray
    active: np.ndarray
    alpha: np.ndarray
    prism_x: np.ndarray
    prism_width: np.ndarray
    designed_intensity: np.ndarray
    designed_disparity: np.ndarray
    designed_parallax: np.ndarray
    intensity_error: np.ndarray
    disparity_error: np.ndarray
    initial_prism_x: np.ndarray
    initial_prism_width: np.ndarray
    initial_alpha: np.ndarray
    history: RelaxationHistory
    disparity_scale: dict = field(default_factory=dict)
    landing_x: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the image."""
        return self.target_intensity.shape

    @property
    def aim_x(self) -> np.ndarray:
        """Aim point of every prism's light on the screen, ndarray of shape (H, W), metres.

        ``landing_x`` where set, else the pixel centres ``pixel_x`` on every row.
        """
        if self.landing_x is not None:
            return np.asarray(self.landing_x, float)
        return np.broadcast_to(np.asarray(self.pixel_x, float), self.shape)

    @property
    def screen_distance(self) -> float:
        """z_h, metres."""
        return self.params.setup.screen_distance
