"""Helpers of the ``pbjax train`` tests: the command run in-process, and a small dataset file
of random-fill maps (no labels: the command labels it for the model's task)."""

import argparse

import numpy as np

from pbjax.train import cli

FAMILIES = ("uniform", "block", "house")


def train(model: str, workdir, sets, *extra) -> int:
    """``pbjax train MODEL --workdir WORKDIR --no-progress [--set S ...] EXTRA``; its exit status."""
    p = argparse.ArgumentParser()
    cli.add_parser(p.add_subparsers())
    argv = ["train", model, "--workdir", str(workdir), "--no-progress", *extra]
    for s in sets:
        argv += ["--set", s]
    return cli.run(p.parse_args(argv))


def save_random_maps(path, seed: int, n: int = 15, shape=(16, 16)) -> None:
    """``n`` random-fill maps (20 % blocked, a free start and goal each; ``train_oracle.random_maps``)
    tagged in turn with the three family names, saved as a dataset file at ``path``."""
    from train_oracle import random_maps

    from pbjax.train import from_problems, save_dataset
    from pbjax.types import make_problems

    occ, start, goal = random_maps(seed, n, shape, fill=0.2)
    problems = make_problems(occ, start, goal, family_id=np.arange(n) % 3, families=FAMILIES)
    save_dataset(path, from_problems(problems, fields=()))
