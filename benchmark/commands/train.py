"""`vinebench train --method M --protocol P`: train a learned method on a protocol's training sets.

One model per distinct training set of the protocol's cells, kept in the model store
(<cache folder>/models, or --models DIR, which `vinebench run --models DIR` then reads). Under
`torchrun --nproc_per_node N -m vinebench train ...` the processes train one model together with
DistributedDataParallel.

Unless OMP_WAIT_POLICY is set, it is set to PASSIVE before torch loads: OpenMP threads that spin
while they wait made training steps 2.5 to 4 times slower (and embedding up to 10 times) on a
2-core machine shared with other processes.
"""

from __future__ import annotations

import os
from pathlib import Path
from vinebench.arguments import seed_int


def register(sub) -> None:
    from vinebench.options import add_data_options, add_validation_option

    p = sub.add_parser("train", help="train a learned method on a protocol's training split(s)")
    p.add_argument("--method", required=True, help="learned method, name or name+variant")
    p.add_argument("--protocol", required=True, help="protocol whose cells' training sets are used")
    add_data_options(p)
    p.add_argument("--recipe", default="auto",
                   help="auto (paper on CUDA, cpu otherwise), paper, cpu or smoke (default: %(default)s)")
    p.add_argument("--epochs", type=int, help="epochs (the recipe's milestones follow)")
    p.add_argument("--batch-size", type=int, help="elements per batch (an even number >= 4)")
    p.add_argument("--seed", type=seed_int, help="training seed (default: the recipe's)")
    add_validation_option(p)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="where to train (default: %(default)s)")
    p.add_argument("--models", "--out", dest="models", type=Path, metavar="DIR",
                   help="model store folder (default: <cache folder>/models); --out is another "
                        "name for it")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted training; with --epochs N past the recipe's, "
                        "continue the kept model of the recipe's plan to N epochs")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=main)


def main(args) -> int:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # read once, when torch loads OpenMP
    from vinebench.nn.runtime import resolve_device
    from vinebench.registry import protocol
    from vinebench.runner import check_training_values, open_data
    from vinebench.synth.presets import preset
    from vinebench.train.cells import train_protocol
    from vinebench.train.distributed import leave, local_device, process_group
    from vinebench.train.modelstore import ModelStore
    from vinebench.train.trainer import curve_of, curve_text

    check_training_values(args.recipe, args.epochs, args.batch_size)
    device = local_device(args.device)
    group = process_group(resolve_device(device))
    say = print if group.main else (lambda text: None)
    try:
        proto = protocol(args.protocol)
        outcomes = train_protocol(
            args.method, args.protocol,
            lambda: open_data(args.data, proto.dataset, preset(args.preset), sensor=proto.sensor),
            recipe=args.recipe, epochs=args.epochs, batch_size=args.batch_size, seed=args.seed,
            validation=args.validation, device=device, models=ModelStore(args.models),
            resume=args.resume, quiet=args.quiet, group=group, say=say)
    finally:
        leave(group)
    for o in outcomes:
        rec = o.model.record
        state = "already trained" if o.model.reused else f"trained in {rec['train_seconds']:.0f} s"
        say(f"{', '.join(o.cells)}: {state}, sha256 {o.model.sha256[:16]}: {o.model.weights}")
        say(curve_text(curve_of(rec)))
    return 0
