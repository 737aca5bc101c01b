"""How well the collision head's probabilities match what happened (docs/model.md §5).

The head (``agents.policy``, ``collision_hidden`` > 0) gives σ(c_a(o)), the predicted
probability that action a ends the episode in this slot (in a collision, or also by leaving the
area: ``LossConfig.collision_label``).  Only the taken action's outcome is ever observed, so
calibration is measured on the taken actions of flown slots: the slots are binned by their
prediction (fixed edges, finer near 0 where nearly every slot lies), and each bin's mean
prediction is set against the fraction of its slots that did end the episode (a reliability
diagram).  The summary numbers are the expected calibration error, ECE = Σ_b (n_b / n)·
|mean prediction_b − observed rate_b| (Naeini et al. 2015, over the bins with slots), and the
Brier score, the mean of (p − y)².  Per action, the mean prediction and the observed rate of
the slots where it was taken.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .loss import collision_labels, flown_batch
from .policy import Params, collision_logits
from .rollout import Rollout

EDGES = (0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
"""Default bin edges of the reliability diagram: most slots have a predicted risk below 1 %."""


@dataclass(frozen=True)
class Calibration:
    """A reliability diagram and its summaries.

    Attributes:
        edges: the bins' edges (bin b is [edges[b], edges[b+1]), the last one closed).
        count: [bins] slots per bin.
        predicted: [bins] mean prediction per bin (NaN where empty).
        observed: [bins] fraction of the bin's slots that ended the episode (NaN where empty).
        ece: expected calibration error over the non-empty bins.
        brier: mean squared error of the predictions.
        action_count, action_predicted, action_observed: [A] the same per taken action.
    """

    edges: np.ndarray
    count: np.ndarray
    predicted: np.ndarray
    observed: np.ndarray
    ece: float
    brier: float
    action_count: np.ndarray
    action_predicted: np.ndarray
    action_observed: np.ndarray

    @property
    def n(self) -> int:
        return int(self.count.sum())

    def rows(self) -> list[dict]:
        """One dict per non-empty bin: ``bin``, ``slots``, ``predicted``, ``observed``."""
        e = self.edges
        return [{"bin": f"[{e[b]:g}, {e[b + 1]:g}{']' if b == len(e) - 2 else ')'}",
                 "slots": int(self.count[b]), "predicted": float(self.predicted[b]),
                 "observed": float(self.observed[b])}
                for b in range(len(self.count)) if self.count[b]]

    def to_dict(self) -> dict:
        return {"ece": self.ece, "brier": self.brier, "slots": self.n, "bins": self.rows(),
                "per_action": [{"action": a, "slots": int(self.action_count[a]),
                                "predicted": float(self.action_predicted[a]),
                                "observed": float(self.action_observed[a])}
                               for a in range(len(self.action_count))]}


def calibration(pred, label, actions=None, n_actions: int = 0,
                edges=EDGES) -> Calibration:
    """The reliability diagram of predictions ``pred`` (probabilities) against outcomes
    ``label`` (0/1), both flat arrays of one length; ``actions`` (the taken action of each,
    in ``range(n_actions)``) for the per-action rows."""
    p = np.asarray(pred, dtype=np.float64).ravel()
    y = np.asarray(label, dtype=np.float64).ravel()
    edges = np.asarray(edges, dtype=np.float64)
    if p.shape != y.shape:
        raise ValueError(f"calibration needs one label per prediction, got {p.size} "
                         f"predictions and {y.size} labels")
    if p.size and (p.min() < 0 or p.max() > 1):
        raise ValueError(f"predictions must be probabilities in [0, 1], got the range "
                         f"[{p.min():g}, {p.max():g}]")
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0) \
            or edges[0] > 0 or edges[-1] < 1:
        raise ValueError(f"bin edges must rise from 0 to 1, got {edges.tolist()}")
    b = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, edges.size - 2)
    count = np.bincount(b, minlength=edges.size - 1)
    with np.errstate(invalid="ignore"):
        predicted = np.bincount(b, p, edges.size - 1) / count
        observed = np.bincount(b, y, edges.size - 1) / count
    full = count > 0
    ece = float((count[full] * np.abs(predicted[full] - observed[full])).sum() / max(p.size, 1))
    brier = float(((p - y) ** 2).mean()) if p.size else float("nan")
    a = np.zeros(p.size, np.int64) if actions is None else np.asarray(actions).ravel()
    A = max(int(n_actions), int(a.max()) + 1 if a.size else 0)
    ac = np.bincount(a, minlength=A)
    with np.errstate(invalid="ignore"):
        ap, ao = np.bincount(a, p, A) / ac, np.bincount(a, y, A) / ac
    return Calibration(edges, count, predicted, observed, ece, brier, ac, ap, ao)


def head_calibration(params: Params, batch: Rollout, label: str = "collision",
                     edges=EDGES) -> Calibration:
    """The head of ``params`` (K copies, or one shared by the K tasks) on the taken actions
    of ``batch``'s flown slots, against ``agents.loss.collision_labels`` (``label``)."""
    if "c1" not in params:
        raise ValueError("head_calibration needs a collision head (collision_hidden > 0)")
    K, M, T, _ = batch.obs.shape
    idx, valid, obs, act = flown_batch(batch)
    p = params if params["c1"].shape[0] == K else {
        n: v.expand(K, *v.shape[1:]) for n, v in params.items()}
    with torch.no_grad():
        c = collision_logits(p, obs).gather(-1, act.unsqueeze(-1)).squeeze(-1)
    y = collision_labels(batch, label).reshape(K, M * T).gather(1, idx)
    v = valid.numpy()
    return calibration(torch.sigmoid(c).numpy()[v], y.numpy()[v], act.numpy()[v],
                       p["c2"].shape[-1], edges)
