"""Registered models. Add a model by writing one module and naming it here."""

from __future__ import annotations

from jaxvib.models.base import Model, apply_inputs, input_value, move_inputs
from jaxvib.models.flexframe import MODEL as FLEXFRAME
from jaxvib.models.halfcar import MODEL as HALFCAR
from jaxvib.models.howitzer import MODEL as HOWITZER

MODELS: dict[str, Model] = {
    HOWITZER.name: HOWITZER,
    HALFCAR.name: HALFCAR,
    FLEXFRAME.name: FLEXFRAME,
}
DEFAULT_MODEL = HOWITZER.name  # what every command and the default study use unless told


def get_model(name: str) -> Model:
    """The registered model called ``name``; a clear error lists the known ones."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(MODELS)}") from None


__all__ = [
    "DEFAULT_MODEL", "FLEXFRAME", "HALFCAR", "HOWITZER", "MODELS", "Model", "apply_inputs",
    "get_model", "input_value", "move_inputs",
]  # fmt: skip
