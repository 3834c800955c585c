"""daq.analysis: channel characterisation as pure functions on measurement tables.

Path loss (`pathloss`), local mean (`local_mean`), shadowing (`shadowing`), Gudmundson
decorrelation (`gudmundson`), small-scale fading (`fading`), antenna comparison (`antennas`),
and `pipeline.analyze_table`, which runs them all and collects per-fit errors.
"""

from daq.analysis.antennas import AntennaFit, compare_antennas
from daq.analysis.errors import AnalysisError
from daq.analysis.fading import FadingFit, fit_fading, nakagami_mle, rician_k_moment
from daq.analysis.gudmundson import GudmundsonFit, fit_gudmundson
from daq.analysis.local_mean import LocalMean, local_mean
from daq.analysis.pathloss import (
    DualSlopeFit,
    PathLossFit,
    bootstrap_path_loss,
    fit_dual_slope,
    fit_path_loss,
    fit_path_loss_tobit,
)
from daq.analysis.pipeline import AnalysisConfig, AnalysisResult, GroupResult, analyze_table
from daq.analysis.shadowing import ShadowingFit, fit_shadowing

__all__ = [
    "AnalysisConfig",
    "AnalysisError",
    "AnalysisResult",
    "AntennaFit",
    "DualSlopeFit",
    "FadingFit",
    "GroupResult",
    "GudmundsonFit",
    "LocalMean",
    "PathLossFit",
    "ShadowingFit",
    "analyze_table",
    "bootstrap_path_loss",
    "compare_antennas",
    "fit_dual_slope",
    "fit_fading",
    "fit_gudmundson",
    "fit_path_loss",
    "fit_path_loss_tobit",
    "fit_shadowing",
    "local_mean",
    "nakagami_mle",
    "rician_k_moment",
]
