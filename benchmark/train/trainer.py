"""The trainer: one learned method, one training split, one plan -> a model in the model store.

`train(method, store, data, plan)` returns the model kept for the same inputs when there is one;
otherwise it trains, checkpointing every epoch, and publishes the final weights. Each epoch draws
its batches from the pair sampler (or the quadruplet sampler, which mines hard negatives with the
network's descriptors at the epoch's start), each batch goes through multistage backprop, and the learning
rate of an epoch comes from the plan's schedule. On CPU a run is a function of its inputs and seed:
a run resumed from a checkpoint ends with the same weights, bit for bit, as one never stopped.

A published model keeps its last checkpoint (`state.pth`), so a longer plan that is the same in
all else (`TrainingPlan.continues`) starts from the longest such kept model instead of from
scratch: it ends as it would have from scratch. With a validation slice (`--validation N`, see
vinebench.train.validation) the network is scored on it before the first epoch and after each;
with or without one, the model record keeps the training curve (`training_curve`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vinebench.data.store import DatasetStore
from vinebench.hashing import config_hash
from vinebench.provenance import provenance
from vinebench.progress import terminal_bar
from vinebench.train import checkpoint as ckpt
from vinebench.train.augment import batch_augmentations
from vinebench.train.distributed import Group
from vinebench.methods.base import Trainable
from vinebench.train.modelstore import STATE_FILE, ModelKey, ModelStore, TrainedModel
from vinebench.train.multistage import multistage_step
from vinebench.train.recipes import TrainingPlan
from vinebench.train.quadruplets import QuadrupletSampler
from vinebench.train.sampler import EpochSampler, PairBatchSampler, chunk_slices
from vinebench.train.tuples import TrainingSet
from vinebench.train.validation import ValidationSlice, hold_out, recall


def model_key(method: Trainable, data: TrainingSet, plan: TrainingPlan) -> ModelKey:
    return ModelKey(method=plan.method, config_hash=config_hash(method.model_config()),
                    split_hash=data.hash(), recipe=plan.recipe, seed=plan.seed,
                    plan_hash=plan.hash())


def train(method: Trainable, store: DatasetStore, data: TrainingSet, plan: TrainingPlan, *,
          models: ModelStore | None = None, resume: bool = False, quiet: bool = False,
          group: Group | None = None, say: Callable[[str], None] = print,
          trained_for: dict | None = None) -> TrainedModel:
    """Train `method`'s network on `data` (clouds from `store`) as `plan` says, or reuse the model
    already kept for the same key. A leftover checkpoint of the same key is continued with
    resume=True and refused otherwise. `trained_for` (the protocol and cells the training was
    made for) goes into the record as it is; it does not key the model."""
    models = models or ModelStore()
    group = group or Group()
    key = model_key(method, data, plan)
    # Only the main process of a distributed training locks: the others wait at its barriers.
    with models.training(key) if group.main else nullcontext():
        return _train(method, store, data, plan, models, key, resume, quiet, group, say,
                      trained_for or {})


def _train(method: Trainable, store: DatasetStore, data: TrainingSet, plan: TrainingPlan,
           models: ModelStore, key: ModelKey, resume: bool, quiet: bool, group: Group,
           say: Callable[[str], None], trained_for: dict) -> TrainedModel:
    found = models.lookup(key)
    if found is not None:
        return found
    path = models.checkpoint(key)
    identity = {"method": plan.method, "config_hash": key.config_hash,
                "split_hash": key.split_hash, "plan_hash": key.plan_hash}
    state, start = None, None
    if path.exists():
        if not resume:
            raise ckpt.ResumeError(f"an unfinished training of {plan.method} left {path}: pass "
                                   "--resume to continue it, or delete it to start again")
        state = ckpt.load(path, identity)
    else:
        start = _predecessor(models, key, plan)
        if start is not None:
            state = ckpt.load(start.state, start.identity)
            state["model"] = torch.load(start.model.weights, map_location="cpu", weights_only=True)
            say(f"continuing the {start.epochs}-epoch model {start.folder} to "
                f"{plan.settings.epochs} epochs, into {models.folder(key)}")
        else:
            older = [m for m in models.siblings(key) if plan.continues(m.record.get("plan"))]
            if older:
                say(f"the kept shorter model {older[0].folder} has no {STATE_FILE} (it predates "
                    "them): training from the first epoch, which ends as continuing it would")
            say(f"training {plan.method} into {models.folder(key)}")
    run = _Run(method, store, data, plan, models, key, identity, group, quiet, say, trained_for)
    if start is not None:
        run.continued_from = {"folder": start.model.key.folder, "epochs": start.epochs,
                              "sha256": start.model.sha256}
    elif state is not None:
        run.continued_from = state.get("continued_from")
    return run.run(state)


@dataclass(frozen=True)
class _Start:
    """A kept model whose plan a longer one continues, with its last checkpoint."""

    model: TrainedModel
    epochs: int
    state: Path

    @property
    def folder(self) -> Path:
        return self.model.folder

    @property
    def identity(self) -> dict:
        k = self.model.key
        return {"method": k.method, "config_hash": k.config_hash, "split_hash": k.split_hash,
                "plan_hash": k.plan_hash}


def _predecessor(models: ModelStore, key: ModelKey, plan: TrainingPlan) -> _Start | None:
    """The kept model with the most epochs that `plan` continues and that kept its last
    checkpoint (models published before checkpoints were kept have none: None then)."""
    best = None
    for model in models.siblings(key):
        state = model.folder / STATE_FILE
        other = model.record.get("plan")
        if not state.is_file() or not plan.continues(other):
            continue
        epochs = int(other["settings"]["epochs"])
        if best is None or epochs > best.epochs:
            best = _Start(model, epochs, state)
    return best


class _Run:
    """One training from its first (or resumed) epoch to the published model."""

    def __init__(self, method: Trainable, store: DatasetStore, data: TrainingSet, plan: TrainingPlan,
                 models: ModelStore, key: ModelKey, identity: dict, group: Group, quiet: bool,
                 say: Callable[[str], None], trained_for: dict | None = None):
        self.method, self.store, self.data, self.plan = method, store, data, plan
        self.models, self.key, self.identity, self.group = models, key, identity, group
        self.quiet, self.say = quiet or not group.main, say
        s = plan.settings
        self.settings = s
        method.initialise(plan.seed)
        self.module = method.training_module()
        self.module.train()
        params = [p for p in self.module.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(params, lr=s.lr, weight_decay=s.weight_decay)
        self.forward, self.no_sync = self.module, None
        if group.distributed:
            from torch.nn.parallel import DistributedDataParallel

            device = next(self.module.parameters()).device
            ddp = DistributedDataParallel(
                self.module, device_ids=[device] if device.type == "cuda" else None,
                find_unused_parameters=True, broadcast_buffers=False)
            self.forward, self.no_sync = ddp, ddp.no_sync
        self.loss_fn = method.training_loss(s.loss, s.quadruplets)
        self.validation: ValidationSlice | None = None
        self.full = data
        if s.validation is not None:
            data, self.validation = hold_out(data, s.validation)
            self.data = data
        self.sampler = make_sampler(data, plan)
        self.history: list[dict] = []
        self.start: dict | None = None  # the validation scores before the first epoch
        self.seconds = 0.0
        self.trained_for = trained_for or {}
        self.continued_from: dict | None = None

    def run(self, state: dict | None) -> TrainedModel:
        torch.manual_seed(self.plan.seed)
        np.random.seed(self.plan.seed % 2**32)
        if state is not None:
            self._restore(state)
            self.say(f"resuming {self.plan.method} at epoch {self.sampler.epoch + 1}/"
                     f"{self.settings.epochs} from {self.models.checkpoint(self.key)}")
        if self.validation is not None and self.start is None:
            self.start = self._validate()
        with terminal_bar(None, f"training {self.plan.method}", "batch", self.quiet) as bar:
            while self.sampler.epoch < self.settings.epochs:
                self._epoch(bar)
                if self.validation is not None:
                    self.history[-1].update(self._validate())
                if self.group.main:
                    ckpt.save(self.models.checkpoint(self.key), self._state())
                self.group.barrier()
        return self._publish()

    def _epoch(self, bar) -> None:
        epoch = self.sampler.epoch
        lr = self.plan.lr(epoch)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        batches = self.sampler.next_epoch(self._descriptors)
        remaining = self.settings.epochs - epoch - 1
        bar.total = bar.n + len(batches) * (1 + remaining)
        bar.refresh()
        started = time.perf_counter()
        losses, positives = [], []
        for step, batch in enumerate(batches):
            loss, pos_per_item = self._step(epoch, step, batch)
            losses.append(loss)
            positives.append(pos_per_item)
            bar.set_postfix(epoch=f"{epoch + 1}/{self.settings.epochs}", loss=f"{loss:.4f}",
                            positives=f"{pos_per_item:.1f}", refresh=False)
            bar.update(1)
        seconds = time.perf_counter() - started
        self.seconds += seconds
        self.history.append({"epoch": epoch + 1, "lr": lr, "batches": len(batches),
                             "elements": int(sum(len(b) for b in batches)),
                             "loss": float(np.mean(losses)) if losses else None,
                             "positives_per_element": float(np.mean(positives)) if positives else None,
                             "seconds": seconds})

    def _step(self, epoch: int, step: int, batch: np.ndarray) -> tuple[float, float]:
        s = self.settings
        pos, neg = self.data.masks(batch)
        slices = chunk_slices(len(batch), s.chunk)
        rows = self.data.store_rows[batch]

        def make_input(j: int):
            part = slices[j]
            clouds = [self.store.cloud(int(r)) for r in rows[part]]
            augment = (batch_augmentations(self.plan.seed, epoch, step, range(part.start, part.stop))
                       if s.augment else None)
            return self.method.training_batch(clouds, augment)

        device = next(self.module.parameters()).device
        self.optimizer.zero_grad(set_to_none=True)
        loss = multistage_step(self.module, self.forward, make_input, slices, self.loss_fn,
                               torch.from_numpy(pos).to(device), torch.from_numpy(neg).to(device),
                               self.group, self.no_sync)
        self.optimizer.step()
        return loss, float(pos.sum(axis=1).mean())

    def _validate(self) -> dict:
        """The network's recall on the validation slice, the random states left as they were (so
        that scoring changes nothing the training draws)."""
        states = ckpt.random_states()
        try:
            rows = self.full.store_rows[self.validation.items]
            score = recall(self.validation, self._embed(rows), self.method.meta.similarity)
        finally:
            ckpt.restore_random_states(states)
        return {"val_recall_at_1": score.recall_at_1, "val_recall_at_1pct": score.recall_at_1pct,
                "val_queries": score.queries}

    def _descriptors(self, items: np.ndarray) -> np.ndarray:
        """The network's descriptors (its first output, in eval mode, without augmentation) of the
        training scans `items`: what a mining sampler ranks negatives by."""
        return self._embed(self.data.store_rows[items])

    def _embed(self, rows: np.ndarray) -> np.ndarray:
        """The network's descriptors of the store's rows `rows`, in eval mode."""
        parts = []
        self.module.eval()
        try:
            with torch.no_grad():
                for part in chunk_slices(len(rows), self.settings.chunk):
                    clouds = [self.store.cloud(int(r)) for r in rows[part]]
                    out = self.module(self.method.training_batch(clouds))
                    parts.append(next(iter(out.values())).float().cpu().numpy())
        finally:
            self.module.train()
        return np.concatenate(parts)

    def _state(self) -> dict:
        return {"identity": self.identity, "plan": self.plan.to_json(),
                "model": self.method.network.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "scheduler": {"epoch": self.sampler.epoch, "lr": self.optimizer.param_groups[0]["lr"]},
                "sampler": self.sampler.state_dict(), "history": self.history,
                "seconds": self.seconds, "random": ckpt.random_states(),
                **({"validation_start": self.start} if self.start is not None else {}),
                **({"continued_from": self.continued_from} if self.continued_from else {})}

    def _restore(self, state: dict) -> None:
        self.method.network.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        try:
            self.sampler.load_state_dict(state["sampler"])
        except Exception as exc:
            raise ckpt.ResumeError(f"checkpoint {self.models.checkpoint(self.key)} does not fit "
                                   f"this run: {exc}") from None
        self.history = list(state["history"])
        self.seconds = float(state["seconds"])
        self.start = state.get("validation_start")
        ckpt.restore_random_states(state["random"])

    def _publish(self) -> TrainedModel:
        if self.group.main:
            record = {
                "method": {"spec": self.plan.method, "name": self.method.meta.name,
                           "config": self.method.model_config(), "config_hash": self.key.config_hash,
                           "params": self.method.meta.params},
                "split": self.full.describe(),
                **({"trained_for": self.trained_for} if self.trained_for else {}),
                "dataset": {"name": self.store.dataset, "fingerprint": self.store.fingerprint,
                            "synthetic": self.store.synthetic},
                "plan": self.plan.to_json(),
                "history": self.history,
                "train_seconds": self.seconds,
                "curve": training_curve(self.history, self.start),
                "clouds_seen": clouds_seen(self.history),
                **({"validation": {**self.validation.describe(), "start": self.start}}
                   if self.validation is not None else {}),
                **({"continued_from": self.continued_from} if self.continued_from else {}),
                "world_size": self.group.world,
                "provenance": provenance(str(next(self.module.parameters()).device), self.plan.seed),
            }
            final = {k: v for k, v in self._state().items() if k != "model"}
            ckpt.save(self.models.folder(self.key) / STATE_FILE, final)
            model = self.models.publish(self.key, self.method.network.state_dict(), record)
        self.group.barrier()
        if not self.group.main:
            model = self.models.lookup(self.key)
        self.method.network.eval()
        return model


CURVE_KEYS = ("clouds", "steps", "loss", "val_recall_at_1", "val_recall_at_1pct", "seconds")


def clouds_seen(history: list[dict]) -> int:
    """The training clouds embedded over a training's epochs (a cloud drawn twice counts twice)."""
    return int(sum(h["elements"] for h in history))


def training_curve(history: list[dict], start: dict | None = None) -> list[dict]:
    """The training curve of a model's epoch history: a point before the first epoch and one after
    each, with the clouds and steps (batches) so far, the epoch's mean loss, the validation
    slice's Recall@1 and Recall@1% (None without a slice) and the training seconds so far."""
    start = start or {}
    points = [{"clouds": 0, "steps": 0, "loss": None,
               "val_recall_at_1": start.get("val_recall_at_1"),
               "val_recall_at_1pct": start.get("val_recall_at_1pct"), "seconds": 0.0}]
    clouds = steps = 0
    seconds = 0.0
    for h in history:
        clouds, steps, seconds = clouds + h["elements"], steps + h["batches"], seconds + h["seconds"]
        points.append({"clouds": clouds, "steps": steps, "loss": h.get("loss"),
                       "val_recall_at_1": h.get("val_recall_at_1"),
                       "val_recall_at_1pct": h.get("val_recall_at_1pct"), "seconds": seconds})
    return points


def curve_of(record: dict) -> list[dict]:
    """A model record's training curve (rebuilt from its history for a model published before
    records kept one)."""
    if "curve" in record:
        return record["curve"]
    return training_curve(record.get("history") or [], (record.get("validation") or {}).get("start"))


def curve_text(curve: list[dict]) -> str:
    from tabulate import tabulate

    return tabulate([{"clouds": p["clouds"], "steps": p["steps"], "loss": p["loss"],
                      "val R@1": p["val_recall_at_1"], "val R@1%": p["val_recall_at_1pct"],
                      "seconds": p["seconds"]} for p in curve],
                    headers="keys", floatfmt=".3f", missingval="-")


def make_sampler(data: TrainingSet, plan: TrainingPlan) -> EpochSampler:
    """The plan's batches: quadruplet tuples when its settings have them, else pairs."""
    s = plan.settings
    if s.quadruplets is not None:
        return QuadrupletSampler(data.positives, data.non_negatives, s.batch_size, plan.seed,
                                 s.quadruplets, s.max_batches)
    return PairBatchSampler(data.positives, s.batch_size, plan.seed, s.max_batches)


def settings_summary(plan: TrainingPlan) -> str:
    """One line for the terminal: recipe, epochs, batch and learning rate."""
    s = plan.settings
    cap = f", at most {s.max_batches} batches an epoch" if s.max_batches else ""
    return (f"recipe {plan.recipe}: {s.epochs} epochs of batches of {s.batch_size} (chunks of "
            f"{s.chunk}){cap}, {s.optimizer} lr {s.lr:g}, weight decay {s.weight_decay:g}, "
            f"seed {plan.seed}")

