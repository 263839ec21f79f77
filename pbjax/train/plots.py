"""Training plots, written as PNG files (matplotlib, Agg backend)."""

from __future__ import annotations

__all__ = ["plot_history"]


def plot_history(history: list, path) -> None:
    """Loss and accuracy per epoch (train and validation) as a two-panel PNG.

    Args:
      history: :func:`pbjax.train.fit`'s records, one dict per epoch with ``epoch`` and
        ``train_`` / ``val_`` ``loss`` and ``accuracy``.
      path: the PNG file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for j, name in enumerate(("loss", "accuracy")):
        ax[j].plot(ep, [h[f"train_{name}"] for h in history], "o-", label="train")
        ax[j].plot(ep, [h[f"val_{name}"] for h in history], "s-", label="validation")
        ax[j].set_xlabel("epoch")
        ax[j].set_ylabel(name)
        ax[j].grid(alpha=0.3)
        ax[j].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
