"""Training for learned planners: labels, datasets, the optax loop, orbax checkpoints."""

from pbjax.train.checkpoint import CheckpointError, CheckpointWarning, build_model, load_model, save_model
from pbjax.train.config import DataConfig, OptimConfig, ScheduleConfig, TrainConfig, load_config
from pbjax.train.data import (
    Dataset,
    augment,
    augment_file,
    batches,
    from_problems,
    generate_dataset,
    load_dataset,
    save_dataset,
    split_indices,
)
from pbjax.train.fit import FitResult, epochs_for_budget, evaluate, fit, make_train_step, rollout_metrics, train_and_evaluate
from pbjax.train.label import cost_to_go, dense_labels, legal_moves, optimal_trajectories, step_features
from pbjax.train.optim import OPTIMIZERS, make_optimizer
from pbjax.train.plots import plot_history

__all__ = [
    "TrainConfig",
    "OptimConfig",
    "DataConfig",
    "ScheduleConfig",
    "load_config",
    "Dataset",
    "from_problems",
    "generate_dataset",
    "augment",
    "augment_file",
    "save_dataset",
    "load_dataset",
    "split_indices",
    "batches",
    "fit",
    "FitResult",
    "evaluate",
    "epochs_for_budget",
    "make_optimizer",
    "OPTIMIZERS",
    "make_train_step",
    "rollout_metrics",
    "train_and_evaluate",
    "plot_history",
    "CheckpointError",
    "CheckpointWarning",
    "build_model",
    "save_model",
    "load_model",
    "legal_moves",
    "cost_to_go",
    "dense_labels",
    "optimal_trajectories",
    "step_features",
]
