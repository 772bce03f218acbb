"""Typed shapes of the dicts the package returns and records.

The records are plain dicts, because they are written as JSON (``lens.json``, ``run.json``,
``metrics.json``, ``sweep.json``) and read back by other tools; these ``TypedDict`` classes
name their keys and value types for readers and for mypy, and change nothing on disk.
"""

from __future__ import annotations

from typing import TypedDict

__all__ = ["ErrorSummary", "PackageRecord", "SimulationMetrics", "LensDimensions"]


class ErrorSummary(TypedDict):
    """Mean, 95th percentile and maximum of an error map over its counted pixels.

    The statistics are in the error's own unit (a fraction for e_i and e_d, metres for
    lengths); ``None`` or NaN when ``count`` is 0.
    """

    mean: float | None
    p95: float | None
    max: float | None
    count: int


class PackageRecord(TypedDict):
    """Which program wrote a record."""

    name: str
    version: str


class SimulationMetrics(TypedDict, total=False):
    """What :func:`anaglyph_caustics.api.simulate` returns and writes as ``metrics.json``.

    Fractions are of the design's lit pixels' light or of the disparity range
    (``disparity_range_m``, Eq. 11's max|D|); lengths in metres. The nested records
    (``photons``, ``parallax``, ``screens``, ``exposure``, ``tracer``, ``parameters``,
    ``screen``, ``tilt``, ``comparison``) are described in docs/simulation-outputs.md; the
    return value adds ``files`` (name → bytes) and ``folder``, which ``metrics.json`` does
    not hold. ``screen``, ``tilt`` and ``comparison`` appear only when that part was run.
    """

    package: PackageRecord
    outline: str
    photons: dict[str, int]
    light_throughput: float
    direct_fraction: float
    stray_light_fraction: float
    energy_on_design_screen_grid_fraction: float
    intensity_error_target: ErrorSummary
    intensity_error_design: ErrorSummary
    disparity_error_target_fraction_of_range: ErrorSummary
    disparity_error_design_fraction_of_range: ErrorSummary
    intensity_correlation: float | None
    intensity_correlation_target: float | None
    disparity_range_m: float
    disparity_error_mean_percent_of_range: float | None
    disparity_error_mean_percent_of_range_target: float | None
    disparity_valid_fraction: float | None
    disparity_stderr_mean_percent_of_range: float | None
    disparity_measured_vs_designed_slope: float | None
    parallax: dict[str, object]
    screens: dict[str, object]
    exposure: dict[str, object]
    intensity_definition: str
    disparity_definition: str
    channel_names: list[str]
    tracer: dict[str, float]
    parameters: dict[str, object]
    screen: dict[str, object]
    tilt: dict[str, object]
    comparison: dict[str, object]
    files: dict[str, int]
    folder: str


class LensDimensions(TypedDict):
    """Physical size of a lens from its row outlines (the report's fabrication section).

    Lengths in metres, volume in m³, mass in kg (at the material's density).
    """

    width_m: float
    depth_m: float
    thickness_m: float
    z_top_m: float
    z_bottom_m: float
    volume_m3: float
    mass_kg: float
    rows: int
