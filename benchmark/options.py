"""The command line's shared options: the data and training options that `run`, `suite`, `train`
and `bench` have in common (their argument types are vinebench.arguments)."""

from __future__ import annotations

from pathlib import Path


def add_data_options(p, many: bool = False) -> None:
    """--data STORE and --preset P, shared by every command that reads a data set; the command
    turns the preset's name into its Preset with `preset(args.preset)`, once."""
    from vinebench.synth.presets import PRESETS

    if many:
        p.add_argument("--data", type=Path, action="append", default=[],
                       help="dataset store folder, once per dataset (default: the synthetic twins)")
    else:
        p.add_argument("--data", type=Path, help="dataset store folder (default: the synthetic twin "
                                                 "of the protocol's dataset)")
    p.add_argument("--preset", default="default", choices=list(PRESETS),
                   help="the twin used when --data is absent (default: %(default)s)")


def add_training_options(p) -> None:
    """--recipe, --epochs, --batch-size and --models: how a learned method run without --weights
    is trained, or where its trained model is (the seed is the command's --seed, when given)."""
    p.add_argument("--recipe", default="auto",
                   help="training recipe of a learned method without --weights: auto (paper on "
                        "CUDA, cpu otherwise), paper, cpu or smoke (default: %(default)s)")
    p.add_argument("--epochs", type=int, help="training epochs (the recipe's milestones follow)")
    p.add_argument("--batch-size", type=int, help="training batch size (an even number >= 4)")
    add_validation_option(p)
    p.add_argument("--models", type=Path, metavar="DIR",
                   help="model store of `vinebench train --models DIR`: use the model trained there "
                        "for the cell (same method, recipe, seed and training scans), never train "
                        "one (default: <cache folder>/models, where a missing model is trained)")


def add_validation_option(p) -> None:
    p.add_argument("--validation", type=int, metavar="N",
                   help="hold N training scans out of training and score the network on them "
                        "before the first epoch and after each (the training curve); a plan with "
                        "a slice keys another model (default: none held out)")


def training_options(args) -> dict:
    """The RunOptions fields of the training options (--seed seeds the training when given)."""
    return {"recipe": args.recipe, "epochs": args.epochs, "batch_size": args.batch_size,
            "train_seed": args.seed, "validation": args.validation, "models": args.models,
            "train_missing": args.models is None}
