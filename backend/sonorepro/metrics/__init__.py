"""Metrics of a follow-up scan against the patient's validation demonstrations (paper Section V-C, and beyond).

Force RMSE at equal time since contact start and the demonstrations' own spread (``force``), force statistics per
phase (``phases``), image PSNR, ZNCC and SSIM against the frames closest in time (``images``), and a vein
compressibility result per compression site from the images (``compressibility``, ``lumen``). ``scan_metrics``
(``report``) gathers them as the JSON the replay command prints. docs/METRICS.md explains the definitions.
"""

from sonorepro.metrics.compressibility import COMPRESSIBLE_MIN, CompressionSite, compression_sites, measure_press
from sonorepro.metrics.errors import ImageMismatchError, MetricsError, MissingImagesError, NoContactError
from sonorepro.metrics.force import ForceRmse, demo_spread_rmse, force_rmse
from sonorepro.metrics.images import ImageScores, image_similarity, zncc
from sonorepro.metrics.lumen import Lumen, segment_lumens
from sonorepro.metrics.phases import ForceStats, PhaseStatistics, phase_statistics
from sonorepro.metrics.report import scan_metrics
from sonorepro.metrics.trace import CONTACT_THRESHOLD_N, ForceTrace, contact_span

__all__ = [
    "COMPRESSIBLE_MIN",
    "CONTACT_THRESHOLD_N",
    "CompressionSite",
    "ForceRmse",
    "ForceStats",
    "ForceTrace",
    "ImageMismatchError",
    "ImageScores",
    "Lumen",
    "MetricsError",
    "MissingImagesError",
    "NoContactError",
    "PhaseStatistics",
    "compression_sites",
    "contact_span",
    "demo_spread_rmse",
    "force_rmse",
    "image_similarity",
    "measure_press",
    "phase_statistics",
    "scan_metrics",
    "segment_lumens",
    "zncc",
]
