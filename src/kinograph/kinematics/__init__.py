"""Kinematic models: SE(3) helpers, joint models (rigid / prismatic / revolute), selection, graph."""

from kinograph.kinematics.models import (
    TYPES,
    FitConfig,
    FitResult,
    Selection,
    estimate_sigma,
    fit_all,
    fit_model,
)
from kinograph.kinematics.structure import fit_pairs, select_structure, spanning_tree

__all__ = [
    "TYPES",
    "FitConfig",
    "FitResult",
    "Selection",
    "estimate_sigma",
    "fit_all",
    "fit_model",
    "fit_pairs",
    "select_structure",
    "spanning_tree",
]
