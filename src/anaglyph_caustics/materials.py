"""Lens materials (dispersion) and the design wavelengths of the anaglyph glasses.

The refractive index of a lens material is given by the Sellmeier formula
(refractiveindex.info "formula 2")::

    n(λ)² = 1 + Σᵢ Bᵢ λ² / (λ² − Cᵢ),   λ in µm, Cᵢ in µm²

or, for any other entry of the refractiveindex.info database, by a table sampled from the
offline copy that the ``refractiveindex`` package ships. Wavelengths are in metres
everywhere in this package; only the Sellmeier coefficients keep the database's µm.

The glasses are represented by two design wavelengths λ_cyan and λ_red (paper, Eqs. 1-2).
The defaults are the Fraunhofer F and C lines, 486.1 nm and 656.3 nm: the radiometric
centroids of Wratten #44A (cyan) and #25 (red) filters under sunlight are ≈486 nm and
≈649 nm, and with these lines the paper's value d_tm ≈ 0.22 z_p for PMMA is reproduced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

__all__ = [
    "Material",
    "Glasses",
    "MATERIALS",
    "get_material",
    "material_from_refractiveindex",
    "sellmeier_index",
    "ZIGZAG_MIN_INDEX",
]

#: The 45° zigzag fill blocks light by total internal reflection only if n > 1/sin 45°.
ZIGZAG_MIN_INDEX = 1.0 / math.sin(math.radians(45.0))


def sellmeier_index(wavelength, b, c):
    """Refractive index from the Sellmeier formula.

    Parameters
    ----------
    wavelength : array_like
        Vacuum wavelength, metres.
    b : sequence of float
        Sellmeier coefficients Bᵢ (dimensionless).
    c : sequence of float
        Sellmeier coefficients Cᵢ, µm².

    Returns
    -------
    ndarray
        Refractive index, same shape as ``wavelength``.
    """
    lam2 = (np.asarray(wavelength, dtype=float) * 1e6) ** 2
    n2 = np.ones_like(lam2)
    for bi, ci in zip(b, c, strict=True):
        n2 = n2 + bi * lam2 / (lam2 - ci)
    return np.sqrt(n2)


@dataclass(frozen=True)
class Material:
    """A dispersive lens material.

    Parameters
    ----------
    name : str
        Short name used on the command line and in ``lens.json``.
    source : str
        Where the dispersion data come from.
    wavelength_range : tuple of float
        ``(min, max)`` vacuum wavelength over which the formula is valid, metres.
    sellmeier_b, sellmeier_c : tuple of float
        Sellmeier coefficients (``c`` in µm²). Empty for a tabulated material.
    table_wavelength, table_index : tuple of float
        Sampled n(λ) (metres, dimensionless) for a tabulated material; empty otherwise.
    density : float
        Mass density, kg/m³ (used for the lens mass only).
    """

    name: str
    source: str
    wavelength_range: tuple[float, float]
    sellmeier_b: tuple[float, ...] = ()
    sellmeier_c: tuple[float, ...] = ()
    table_wavelength: tuple[float, ...] = field(default=(), repr=False)
    table_index: tuple[float, ...] = field(default=(), repr=False)
    density: float = 1180.0

    def __post_init__(self):
        if not self.sellmeier_b and not self.table_wavelength:
            raise InputError(
                f"material {self.name!r} has neither Sellmeier coefficients nor a table; "
                "give B and C coefficients"
            )
        if len(self.sellmeier_b) != len(self.sellmeier_c):
            raise InputError(
                f"material {self.name!r}: {len(self.sellmeier_b)} B but "
                f"{len(self.sellmeier_c)} C Sellmeier coefficients; give as many of each"
            )
        lo, hi = self.wavelength_range
        if not (0 < lo < hi):
            raise InputError(
                f"material {self.name!r}: wavelength range {self.wavelength_range} m is not "
                "an interval of positive wavelengths"
            )

    @property
    def kind(self) -> str:
        """``"sellmeier"`` or ``"table"``."""
        return "sellmeier" if self.sellmeier_b else "table"

    def check_wavelength(self, wavelength, what="wavelength"):
        """Raise :class:`InputError` if any wavelength lies outside the formula's range."""
        w = np.atleast_1d(np.asarray(wavelength, dtype=float))
        lo, hi = self.wavelength_range
        bad = (w < lo * (1 - 1e-9)) | (w > hi * (1 + 1e-9)) | ~np.isfinite(w)
        if np.any(bad):
            raise InputError(
                f"{what} {w[bad][0] * 1e9:.1f} nm is outside the range of {self.name}'s "
                f"dispersion formula ({lo * 1e9:.1f}-{hi * 1e9:.1f} nm); "
                "choose a wavelength inside it or another material"
            )

    def refractive_index(self, wavelength, *, check=True):
        """Refractive index n(λ).

        Parameters
        ----------
        wavelength : array_like
            Vacuum wavelength, metres.
        check : bool
            Raise :class:`InputError` for wavelengths outside the valid range.

        Returns
        -------
        ndarray or float
            n, same shape as ``wavelength``.
        """
        if check:
            self.check_wavelength(wavelength)
        w = np.asarray(wavelength, dtype=float)
        if self.kind == "sellmeier":
            n = sellmeier_index(w, self.sellmeier_b, self.sellmeier_c)
        else:
            n = np.interp(w, np.asarray(self.table_wavelength), np.asarray(self.table_index))
        return float(n) if n.ndim == 0 else n

    def to_dict(self) -> dict:
        """JSON-ready description (coefficients included)."""
        d = {
            "name": self.name,
            "source": self.source,
            "kind": self.kind,
            "wavelength_range_m": list(self.wavelength_range),
            "density_kg_m3": self.density,
        }
        if self.kind == "sellmeier":
            d["formula"] = "n^2 = 1 + sum_i B_i lambda^2 / (lambda^2 - C_i), lambda in um"
            d["sellmeier_B"] = list(self.sellmeier_b)
            d["sellmeier_C_um2"] = list(self.sellmeier_c)
        else:
            d["table_wavelength_m"] = list(self.table_wavelength)
            d["table_index"] = list(self.table_index)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Material":
        """Inverse of :meth:`to_dict`."""
        return cls(
            name=d["name"],
            source=d["source"],
            wavelength_range=tuple(d["wavelength_range_m"]),
            sellmeier_b=tuple(d.get("sellmeier_B", ())),
            sellmeier_c=tuple(d.get("sellmeier_C_um2", ())),
            table_wavelength=tuple(d.get("table_wavelength_m", ())),
            table_index=tuple(d.get("table_index", ())),
            density=d.get("density_kg_m3", 1180.0),
        )


#: Presets; coefficients from ``shared/reference/physical-data.md``.
MATERIALS: dict[str, Material] = {
    "pmma": Material(
        name="pmma",
        source="PMMA, Szczurowski 2013 (refractiveindex.info), 23 °C",
        wavelength_range=(0.4047e-6, 1.083e-6),
        sellmeier_b=(0.99654, 0.18964, 0.00411),
        sellmeier_c=(0.00787, 0.02191, 3.85727),
        density=1180.0,
    ),
    "pmma-sultanova": Material(
        name="pmma-sultanova",
        source="PMMA, Sultanova et al. 2009, Acta Phys. Pol. A 116, 585, 20 °C",
        wavelength_range=(0.4368e-6, 1.052e-6),
        sellmeier_b=(1.1819,),
        sellmeier_c=(0.011313,),
        density=1180.0,
    ),
    "polycarbonate": Material(
        name="polycarbonate",
        source="Polycarbonate, Sultanova et al. 2009, 20 °C",
        wavelength_range=(0.4368e-6, 1.052e-6),
        sellmeier_b=(1.4182,),
        sellmeier_c=(0.021304,),
        density=1200.0,
    ),
    "n-bk7": Material(
        name="n-bk7",
        source="Schott N-BK7, Schott optical glass catalogue",
        wavelength_range=(0.3e-6, 2.5e-6),
        sellmeier_b=(1.03961212, 0.231792344, 1.01046945),
        sellmeier_c=(0.00600069867, 0.0200179144, 103.560653),
        density=2510.0,
    ),
}


def material_from_refractiveindex(shelf: str, book: str, page: str, *, density=1180.0) -> Material:
    """Any material of the refractiveindex.info database, from its offline copy.

    The index is sampled every 0.5 nm over the visible part (350-850 nm) of the entry's
    range and interpolated linearly (error below 1e-7 for smooth dispersion).

    Parameters
    ----------
    shelf, book, page : str
        The database entry, e.g. ``("organic", "poly_methyl_methacrylate", "Szczurowski")``.
    density : float
        Mass density, kg/m³.
    """
    try:
        import refractiveindex
    except ImportError as exc:  # pragma: no cover - it is a hard dependency
        raise InputError(
            "the refractiveindex package is missing; pip install refractiveindex"
        ) from exc
    try:
        mat = refractiveindex.RefractiveIndexMaterial(shelf=shelf, book=book, page=page)
        lo_nm, hi_nm = mat.get_wl_range(unit="nm", quantity="n")
    except Exception as exc:
        raise InputError(
            f"refractiveindex.info entry {shelf}/{book}/{page} not found or unreadable ({exc}); "
            "check the shelf, book and page names (refractiveindex.search helps)"
        ) from exc
    lo_nm, hi_nm = max(lo_nm, 350.0), min(hi_nm, 850.0)
    if not lo_nm < hi_nm:
        raise InputError(
            f"refractiveindex.info entry {shelf}/{book}/{page} has no data in the visible range; "
            "choose a transparent material"
        )
    wl_nm = np.arange(np.ceil(lo_nm * 2) / 2, hi_nm + 1e-9, 0.5)
    n = np.real(np.asarray(mat.get_refractive_index(wl_nm, unit="nm"), dtype=complex))
    return Material(
        name=f"{shelf}/{book}/{page}",
        source=f"refractiveindex.info database, {shelf}/{book}/{page}",
        wavelength_range=(float(wl_nm[0]) * 1e-9, float(wl_nm[-1]) * 1e-9),
        table_wavelength=tuple(float(w) * 1e-9 for w in wl_nm),
        table_index=tuple(float(v) for v in n),
        density=density,
    )


def get_material(spec) -> Material:
    """Resolve a material from a preset name, ``"shelf/book/page"`` or a :class:`Material`."""
    if isinstance(spec, Material):
        return spec
    key = str(spec).strip().lower()
    if key in MATERIALS:
        return MATERIALS[key]
    if str(spec).count("/") == 2:
        return material_from_refractiveindex(*str(spec).split("/"))
    raise InputError(
        f"unknown material {spec!r}; use one of {', '.join(MATERIALS)} or a refractiveindex.info "
        "entry written shelf/book/page"
    )


#: Smallest λ_red - λ_cyan, metres: red and cyan anaglyph filters pass bands about 100 nm
#: wide whose centroids lie well over 100 nm apart; design wavelengths closer than this
#: lie in one filter's band and give almost no disparity (d ∝ n(λ_cyan) - n(λ_red)).
MIN_WAVELENGTH_SEPARATION = 30e-9


@dataclass(frozen=True)
class Glasses:
    """Design wavelengths of the red/cyan glasses (paper, Eqs. 1-2).

    Parameters
    ----------
    wavelength_cyan : float
        λ_cyan, metres (default 486.1 nm, Fraunhofer F; the cyan filter's centroid).
    wavelength_red : float
        λ_red, metres (default 656.3 nm, Fraunhofer C; near the red filter's centroid).
    source : str
        Where the two wavelengths come from, for the records: ``"fixed"`` (given, or the
        defaults), or a description such as the one
        :func:`anaglyph_caustics.simulation.spectra.glasses_from_filters` writes.

    Notes
    -----
    Convention: the red filter is over the left eye and the cyan filter over the right.
    """

    wavelength_cyan: float = 486.1e-9
    wavelength_red: float = 656.3e-9
    source: str = "fixed"

    def __post_init__(self):
        c, r = self.wavelength_cyan, self.wavelength_red
        if not (np.isfinite(c) and np.isfinite(r) and 0 < c < r):
            raise InputError(
                f"glasses wavelengths cyan={c * 1e9:.1f} nm, red={r * 1e9:.1f} nm: cyan must be "
                "shorter than red and both positive"
            )
        if r - c < MIN_WAVELENGTH_SEPARATION:
            raise InputError(
                f"glasses wavelengths cyan={c * 1e9:.1f} nm and red={r * 1e9:.1f} nm are only "
                f"{(r - c) * 1e9:.3g} nm apart: red and cyan filters pass bands about 100 nm "
                f"wide, so wavelengths closer than {MIN_WAVELENGTH_SEPARATION * 1e9:g} nm give "
                "two nearly identical views and almost no disparity; give the filters' own "
                "wavelengths (defaults 486.1 and 656.3 nm)"
            )

    @property
    def wavelength_mean(self) -> float:
        """λ_∅ = (λ_red + λ_cyan)/2, metres (paper, Eq. 8)."""
        return 0.5 * (self.wavelength_cyan + self.wavelength_red)

    def indices(self, material: Material) -> tuple[float, float, float]:
        """``(n_cyan, n_red, n_mean)`` of ``material``; refuses an unusable material.

        Raises
        ------
        InputError
            If a wavelength lies outside the material's formula, or if n(λ_red) ≤ 1/sin 45°,
            so that the 45° zigzag fill of §4 could not block light.
        """
        material.check_wavelength(self.wavelength_cyan, "cyan design wavelength")
        material.check_wavelength(self.wavelength_red, "red design wavelength")
        n_c = float(material.refractive_index(self.wavelength_cyan))
        n_r = float(material.refractive_index(self.wavelength_red))
        n_m = float(material.refractive_index(self.wavelength_mean))
        if n_r <= ZIGZAG_MIN_INDEX:
            raise InputError(
                f"material {material.name} has n={n_r:.4f} at {self.wavelength_red * 1e9:.1f} nm, "
                f"not above 1/sin45°={ZIGZAG_MIN_INDEX:.4f}: the 45° zigzag fill cannot block "
                "light; "
                "choose a material of higher index"
            )
        if n_c <= n_r:
            raise InputError(
                f"material {material.name} has no normal dispersion between the design "
                "wavelengths (n_cyan <= n_red); choose a dispersive material"
            )
        return n_c, n_r, n_m

    def to_dict(self) -> dict:
        """JSON-ready description."""
        return {
            "wavelength_cyan_m": self.wavelength_cyan,
            "wavelength_red_m": self.wavelength_red,
            "wavelength_mean_m": self.wavelength_mean,
            "source": self.source,
            "convention": "red filter over the left eye, cyan over the right",
        }
