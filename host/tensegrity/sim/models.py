"""The simulator's models by name: v1 (model.py, the first calibration), v2 (model_v2.py,
parameters from datasheets and the paper where they exist) and v3 (model_v3.py, v2 converged
in its step, with a rigid replica that is a frame). Runs record theirs."""

from __future__ import annotations

from typing import Any

DEFAULT_MODEL = "v3"
MODELS = ("v1", "v2", "v3")


def default_params(model: str = DEFAULT_MODEL) -> Any:
    if model == "v1":
        from .model import SimParams

        return SimParams()
    if model == "v2":
        from .model_v2 import SimParamsV2

        return SimParamsV2()
    if model == "v3":
        from .model_v3 import SimParamsV3

        return SimParamsV3()
    raise ValueError(f"unknown simulator model {model!r}; models: {', '.join(MODELS)}")


def params_from(model: str, values: dict[str, Any]) -> Any:
    """A model's parameters from run.json's record of them."""
    return default_params(model).with_(**values)
