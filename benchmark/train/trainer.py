"""The trainer: one learned method, one training split, one plan -> a model in the model store.

`train(method, store, data, plan)` returns the model kept for the same inputs when there is one;
otherwise it trains, checkpointing every epoch, and publishes the final weights. Each epoch draws
its batches from the pair sampler (or the quadruplet sampler, which mines hard negatives with the
network's descriptors at the epoch's start), each batch goes through multistage backprop, and the learning
rate of an epoch comes from the plan's schedule. On CPU a run is a function of its inputs and seed:
a run resumed from a checkpoint ends with the same weights, bit for bit, as one never stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext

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
from vinebench.train.modelstore import ModelKey, ModelStore, TrainedModel
from vinebench.train.multistage import multistage_step
from vinebench.train.recipes import TrainingPlan
from vinebench.train.quadruplets import QuadrupletSampler
from vinebench.train.sampler import EpochSampler, PairBatchSampler, chunk_slices
from vinebench.train.tuples import TrainingSet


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
    state = None
    if path.exists():
        if not resume:
            raise ckpt.ResumeError(f"an unfinished training of {plan.method} left {path}: pass "
                                   "--resume to continue it, or delete it to start again")
        state = ckpt.load(path, identity)
    else:
        say(f"training {plan.method} into {models.folder(key)}")
    return _Run(method, store, data, plan, models, key, identity, group, quiet, say,
                trained_for).run(state)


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
        self.sampler = make_sampler(data, plan)
        self.history: list[dict] = []
        self.seconds = 0.0
        self.trained_for = trained_for or {}

    def run(self, state: dict | None) -> TrainedModel:
        torch.manual_seed(self.plan.seed)
        np.random.seed(self.plan.seed % 2**32)
        if state is not None:
            self._restore(state)
            self.say(f"resuming {self.plan.method} at epoch {self.sampler.epoch + 1}/"
                     f"{self.settings.epochs} from {self.models.checkpoint(self.key)}")
        with terminal_bar(None, f"training {self.plan.method}", "batch", self.quiet) as bar:
            while self.sampler.epoch < self.settings.epochs:
                self._epoch(bar)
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

    def _descriptors(self, items: np.ndarray) -> np.ndarray:
        """The network's descriptors (its first output, in eval mode, without augmentation) of the
        training scans `items`: what a mining sampler ranks negatives by."""
        rows = self.data.store_rows[items]
        parts = []
        self.module.eval()
        try:
            with torch.no_grad():
                for part in chunk_slices(len(items), self.settings.chunk):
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
                "seconds": self.seconds, "random": ckpt.random_states()}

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
        ckpt.restore_random_states(state["random"])

    def _publish(self) -> TrainedModel:
        if self.group.main:
            record = {
                "method": {"spec": self.plan.method, "name": self.method.meta.name,
                           "config": self.method.model_config(), "config_hash": self.key.config_hash,
                           "params": self.method.meta.params},
                "split": self.data.describe(),
                **({"trained_for": self.trained_for} if self.trained_for else {}),
                "dataset": {"name": self.store.dataset, "fingerprint": self.store.fingerprint,
                            "synthetic": self.store.synthetic},
                "plan": self.plan.to_json(),
                "history": self.history,
                "train_seconds": self.seconds,
                "world_size": self.group.world,
                "provenance": provenance(str(next(self.module.parameters()).device), self.plan.seed),
            }
            model = self.models.publish(self.key, self.method.network.state_dict(), record)
        self.group.barrier()
        if not self.group.main:
            model = self.models.lookup(self.key)
        self.method.network.eval()
        return model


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

