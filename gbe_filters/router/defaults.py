"""The router's default model: the shipped one, or a physics stand-in while none is shipped."""

from __future__ import annotations

import numpy as np

from gbe_filters.errors import ModelFileError
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.model.physics import physics_theta

PHYSICS_REL_STD = 0.01
"""Relative std of each sub-parameter of the physics stand-in model (1 %)."""


def physics_model(rel_std: float = PHYSICS_REL_STD) -> GreyBoxModel:
    """Grey-box model with the exact physics theta (:func:`~gbe_filters.model.physics.physics_theta`) and a small diagonal covariance."""
    th = physics_theta()
    cov = np.diag((rel_std * np.abs(th)) ** 2)
    return GreyBoxModel(
        {"main": th, "tail": th}, {"main": cov, "tail": cov}, metadata={"source": "physics_theta"}
    )


def default_model() -> tuple[GreyBoxModel, str]:
    """The shipped default model, or -- while it is not shipped -- :func:`physics_model`.

    Returns the model and where it came from (``"default_model.json"`` or ``"physics_theta"``).
    """
    try:
        return GreyBoxModel.default(), "default_model.json"
    except (FileNotFoundError, ModelFileError):
        return physics_model(), "physics_theta"
