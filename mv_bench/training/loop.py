"""``mv-bench train``'s loop: every ensemble member trained on its own batches in one
optimiser step (:class:`EnsembleTrainer`), per-member early stopping
(:class:`EarlyStopping`), each member's best weights (:class:`BestWeights`), and
:func:`fit`, the epochs.
"""
from __future__ import annotations

import time

import numpy as np

from mv_bench.training.config import DEFAULT_PATIENCE, TrainError
from mv_bench.training.data import process_obs


class EnsembleTrainer:
    """One optimiser step moves every member of ``algo`` (a BCEnsemble) on its own batch.

    Args:
        algo: the BCEnsemble.
        train, valid: splits from :func:`load_split`.
        batch_size: per member.
        seed: run seed; member m shuffles with ``member_seed(seed, m, 1)``.
    """

    def __init__(self, algo, train: dict, valid: dict | None, batch_size: int, seed: int, modalities: dict):
        import torch

        from mv_bench.training.ensemble import member_seed

        self.algo = algo
        self.policy = algo.nets["policy"]
        self.device = algo.device
        self.n = self.policy.n
        self.train_data = train
        self.valid_data = valid
        self.modalities = modalities
        self.n_train = len(train["actions"])
        self.batch_size = min(batch_size, self.n_train)
        self.steps_per_epoch = max(1, self.n_train // self.batch_size)
        self.generators = [torch.Generator().manual_seed(member_seed(seed, m, 1)) for m in range(self.n)]
        self.optimizer = make_optimizer(algo.optim_params.policy, self.policy.parameters())
        rate = algo.optim_params.policy.learning_rate
        self.initial_lr, self.lr_decay = float(rate.initial), float(rate.decay_factor)
        self.lr_schedule = sorted(int(e) for e in rate.epoch_schedule)

    def epoch_indices(self):
        """(steps, n, batch) sample indices: each member's own permutation, batched."""
        import torch

        steps, b = self.steps_per_epoch, self.batch_size
        perms = [torch.randperm(self.n_train, generator=g)[: steps * b] for g in self.generators]
        return torch.stack(perms).reshape(self.n, steps, b).transpose(0, 1)

    def batch(self, data: dict, idx):
        """Network inputs for indices ``idx`` ((n, B) per member, or (B,) shared)."""
        obs = {k: v[idx].to(self.device, non_blocking=True) for k, v in data["obs"].items()}
        return process_obs(obs, self.modalities), data["actions"][idx].to(self.device)

    def step(self, idx) -> float:
        """One optimiser step on per-member indices (n, B); returns the members' mean loss."""
        obs, actions = self.batch(self.train_data, idx)
        predictions = self.policy(obs, shared=False)
        losses = self.algo.member_losses(predictions, actions)
        self.optimizer.zero_grad(set_to_none=True)
        losses.sum().backward()
        self.optimizer.step()
        return float(losses.detach().mean())

    def learning_rate(self, epoch: int) -> float:
        """The learning rate of epoch ``epoch`` (1-based): ``learning_rate.initial`` times
        ``decay_factor`` for every epoch of ``epoch_schedule`` before it (robomimic's
        MultiStepLR, stepped at the end of each epoch: with [40], epochs 41 on)."""
        return self.initial_lr * self.lr_decay ** sum(1 for e in self.lr_schedule if e < epoch)

    def train_epoch(self, epoch: int) -> float:
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate(epoch)
        self.algo.set_train()
        losses = [self.step(idx) for idx in self.epoch_indices()]
        return float(np.mean(losses))

    def validate(self, epoch: int = 0, chunk: int = 512) -> dict:
        """Per-member validation losses (n,), the ensemble-mean action's loss and the
        members' spread (std across members, mean over samples and action dims)."""
        import torch

        self.algo.set_eval()
        data = self.valid_data
        n_valid = len(data["actions"])
        member_sum = torch.zeros(self.n)
        mean_sum, spread_sum = 0.0, 0.0
        with torch.no_grad():
            for start in range(0, n_valid, chunk):
                idx = torch.arange(start, min(start + chunk, n_valid))
                obs, actions = self.batch(data, idx)
                predictions = self.policy(obs, shared=True)
                member_sum += self.algo.member_losses(predictions, actions).cpu() * len(idx)
                mean = predictions.mean(dim=0, keepdim=True)
                mean_sum += float(self.algo.member_losses(mean, actions)[0]) * len(idx)
                if self.n > 1:
                    spread_sum += float(predictions.std(dim=0).mean()) * len(idx)
        return {"member_losses": (member_sum / n_valid).numpy(), "ensemble_loss": mean_sum / n_valid,
                "spread": spread_sum / n_valid}


def make_optimizer(optim_params, parameters):
    import torch

    lr = optim_params.learning_rate.initial
    l2 = optim_params.regularization.L2
    kind = optim_params.get("optimizer_type", "adam")
    if kind == "adam":
        return torch.optim.Adam(parameters, lr=lr, weight_decay=l2)
    if kind == "adamw":
        return torch.optim.AdamW(parameters, lr=lr, weight_decay=l2)
    if kind == "sgd":
        return torch.optim.SGD(parameters, lr=lr, weight_decay=l2)
    raise TrainError(f"algo.optim_params.policy.optimizer_type {kind!r} is not supported (adam, adamw, sgd)")


class EarlyStopping:
    """Per-member early stopping on validation losses.

    ``update(epoch, losses)`` takes the members' losses (a scalar for one model) and
    returns the boolean mask of members that improved (strictly below their best so
    far). ``done`` is True once every member has gone ``patience`` epochs without
    improving: with one member whose best epoch is b, after epoch b + patience.
    """

    def __init__(self, patience: int = DEFAULT_PATIENCE, members: int = 1):
        if patience < 1:
            raise ValueError("patience must be at least 1")
        self.patience = patience
        self.best = np.full(members, np.inf)
        self.best_epoch = np.zeros(members, dtype=int)
        self.epoch = 0

    def update(self, epoch: int, losses) -> np.ndarray:
        losses = np.broadcast_to(np.asarray(losses, dtype=float), self.best.shape)
        improved = losses < self.best
        self.best = np.where(improved, losses, self.best)
        self.best_epoch = np.where(improved, epoch, self.best_epoch)
        self.epoch = epoch
        return improved

    @property
    def done(self) -> bool:
        return bool(np.all(self.epoch - self.best_epoch >= self.patience))


class BestWeights:
    """Keeps each member's best parameters and buffers of an EnsembleActor (or any module
    whose tensors all have a leading member dimension)."""

    def __init__(self, module):
        self.module = module
        self.state = {k: v.detach().clone() for k, v in module.state_dict().items()}

    def update(self, improved) -> None:
        import torch

        mask = torch.as_tensor(np.asarray(improved, dtype=bool))
        if not mask.any():
            return
        for k, v in self.module.state_dict().items():
            m = mask.to(v.device).reshape(-1, *([1] * (v.dim() - 1)))
            self.state[k] = torch.where(m, v.detach(), self.state[k])

    def restore(self) -> None:
        self.module.load_state_dict(self.state)


def fit(train_epoch, validate, best: BestWeights, max_epochs: int, patience: int, members: int, log=None,
        start=None, epoch_done=None, progress: bool = False, keep_best: bool = True):
    """The training loop: ``train_epoch(epoch) -> train loss``, ``validate(epoch) ->
    {"member_losses": (n,), ...}``; keeps each member's best weights in ``best``, stops
    early (:class:`EarlyStopping`), restores the best weights. Returns a summary dict.
    With ``keep_best`` False it trains all ``max_epochs`` and ends with the last epoch's
    weights (the validation losses and best epochs are still measured and reported).

    ``start``: the loop's state after an earlier run's last finished epoch
    (``{"epoch", "best", "best_epoch", "history"}``, as ``epoch_done`` receives it), to go
    on from; ``epoch_done(state)`` is called after every epoch, before ``log``.
    ``progress``: a tqdm bar over the epochs (shown on a terminal)."""
    from tqdm import tqdm

    stopper = EarlyStopping(patience, members)
    history, epoch = [], 0
    if start is not None:
        epoch, history = start["epoch"], list(start["history"])
        stopper.best, stopper.best_epoch = np.array(start["best"], dtype=float), np.array(start["best_epoch"], dtype=int)
        stopper.epoch = epoch
    bar = tqdm(total=max_epochs, initial=epoch, desc="epochs", unit="epoch", disable=None if progress else True)
    for epoch in range(epoch + 1, max_epochs + 1) if not stopper.done else ():
        start_time = time.perf_counter()
        train_loss = train_epoch(epoch)
        result = validate(epoch)
        improved = stopper.update(epoch, result["member_losses"])
        if keep_best:  # otherwise the weights the loop ends with are the ones kept
            best.update(improved)
        record = {"epoch": epoch, "train_loss": train_loss,
                  "valid_loss": float(np.mean(result["member_losses"])),
                  "valid_member_losses": [float(x) for x in np.atleast_1d(result["member_losses"])],
                  **{k: float(v) for k, v in result.items() if k != "member_losses"},
                  "improved": [bool(x) for x in improved], "seconds": time.perf_counter() - start_time}
        history.append(record)
        if epoch_done is not None:
            epoch_done({"epoch": epoch, "best": stopper.best.tolist(), "best_epoch": stopper.best_epoch.tolist(),
                        "history": history})
        if log is not None:
            log(record)
        bar.update(1)
        bar.set_postfix(valid=f"{record['valid_loss']:.4f}")
        if keep_best and stopper.done:
            break
    bar.close()
    if keep_best:
        best.restore()
    return {"epochs": epoch, "stopped_early": keep_best and stopper.done, "best_epochs": stopper.best_epoch.tolist(),
            "best_valid_losses": stopper.best.tolist(), "weights": "best" if keep_best else "last",
            "history": history}
