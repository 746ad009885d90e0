"""Training of the spectrum transformer (paper §III-C) and the GRT baseline.

* :mod:`.recipes` — the stage table (what each stage/branch trains and is judged on), :class:`TrainConfig`,
  the objectives;
* :mod:`.loop` — :func:`train`: one stage on cached traces or on the simulation stream (held-out
  validation, best-checkpoint selection, early stopping, exact resume, cumulative compute);
* :mod:`.distributed` — DDP set-up (``torchrun``);
* :mod:`.calibration` — held-out velocity metrics (RMSE, bias, coverage, NLL) and the stage-3 calibration.
"""

from unrio.model.training.calibration import calibrate, velocity_metrics
from unrio.model.training.loop import TrainResult, build_model, evaluate, prepare_entries, train
from unrio.model.training.recipes import STAGES, TrainConfig, load_train_config, recipe

__all__ = ["STAGES", "TrainConfig", "TrainResult", "build_model", "calibrate", "evaluate", "load_train_config",
           "prepare_entries", "recipe", "train", "velocity_metrics"]
