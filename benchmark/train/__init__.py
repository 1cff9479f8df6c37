"""Training the learned methods on any protocol's training split (`vinebench train`).

Modules: losses (TSAP, Matryoshka, multi-descriptor TSAP, batch-hard contrastive), tuples (positives
and non-negatives of a split), sampler (MinkLoc3Dv2's pair batches, chunks, sharding), augment
(docs/reference.md section 1), multistage (multistage backprop), recipes (paper / cpu / smoke), checkpoint,
modelstore (trained models in the cache folder), trainer (`train`), cells (per protocol),
distributed (torchrun), interface (`Trainable`, what a learned method implements). Importing this
package imports nothing heavy; its modules import torch.
"""
