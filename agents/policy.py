"""The paper's policy network with its parameters stacked on a leading task axis.

The network (§V.A): ``obs_dim → 50 → 20 → n_actions``, ReLU, softmax over the actions.  Its
parameters are a plain ``dict`` of tensors, each with a leading axis K: ``w1 [K, D, 50]``,
``b1 [K, 1, 50]``, ``w2 [K, 50, 20]``, ``b2 [K, 1, 20]``, ``w3 [K, 20, A]``, ``b3 [K, 1, A]``.
``logits(params, obs [K, M, D])`` runs the K copies θ_1..θ_K in one batched matmul
(``torch.baddbmm``), so K task-specific policies are trained by one forward and one backward.
Adam is elementwise, so one optimiser over the stacked tensors with a loss *summed* over tasks is
exactly K independent Adams (tested).

Parameters are functional (a dict in, logits out), which is what MAML's differentiable inner
updates and Reptile's parameter arithmetic need; ``TorchPolicy`` adapts one copy to the
``Policy`` protocol of ``agents.protocol``.

An optional *collision head* (``PolicySpec.collision_hidden`` > 0, off by default: the paper's
net; docs/model.md §5, "The collision head"), a learned safety layer after Dalal et al. 2018:
a second small net on the same observation, ``obs_dim → collision_hidden → n_actions`` (ReLU),
its own parameters ``c1 [K, D, H]``, ``cb1 [K, 1, H]``, ``c2 [K, H, A]``, ``cb2 [K, 1, A]``,
gives collision logits ``c(o) ∈ R^A``, σ(c_a) the probability that action a ends the episode in
a collision in this slot.  The action logits become ``h_a(o) − β·softplus(c_a(o))`` with c
detached (softplus(c) = −log(1 − σ(c)): the log-probability of *not* colliding, so β = 1 is
π(a) ∝ π_h(a)·(1 − P(collision | o, a)) and β > 1 sharpens it): the policy turns away from
actions predicted to collide while REINFORCE never trains the head; the head learns only from
the supervised term of ``agents.loss.collision_loss``.  The head's output layer starts at
zero (c = 0 for every action), so the initial policy is the paper's net's.  β travels with
the parameters as a fifth key ``cbeta [K, 1, 1]`` (every learner, adaptation and checkpoint
carries it like the weights; it receives an exactly zero gradient, so no optimiser moves it).
A uniform collision logit shifts every action alike and changes no probability.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from uavswarm.config import WorldConfig
from uavswarm.core import SENSED_WIDTH, collector_obs_dim, intruder_obs_dim

from . import _kernels

PARAM_NAMES = ("w1", "b1", "w2", "b2", "w3", "b3")
HEAD_NAMES = ("c1", "cb1", "c2", "cb2", "cbeta")
"""The collision head's parameters (present only with ``PolicySpec.collision_hidden`` > 0)."""
Params = dict[str, torch.Tensor]


@dataclass(frozen=True)
class PolicySpec:
    """What is needed to rebuild a policy: sizes and the observation layout it reads.

    ``layout`` names the observation layout (role, its dimensions and options), so a checkpoint
    made for another layout is refused with a clear error instead of silently misreading inputs.
    ``collision_hidden``: the collision head's hidden units (0: no head, the paper's net);
    ``collision_beta``: its β in the action logits ``h − β·softplus(c)`` (module docstring).
    A spec without the head writes the paper's net's dict (no collision keys).
    """

    obs_dim: int
    n_actions: int
    hidden: tuple[int, ...] = (50, 20)
    layout: str = ""
    collision_hidden: int = 0
    collision_beta: float = 0.0

    @classmethod
    def for_collector(cls, cfg: WorldConfig, hidden=(50, 20), collision_hidden: int = 0,
                      collision_beta: float = 0.0) -> PolicySpec:
        return cls(collector_obs_dim(cfg), cfg.n_actions, tuple(hidden), collector_layout(cfg),
                   int(collision_hidden), float(collision_beta) if collision_hidden else 0.0)

    @classmethod
    def for_intruder(cls, cfg: WorldConfig, hidden=(50, 20)) -> PolicySpec:
        return cls(intruder_obs_dim(cfg), cfg.intruder_headings, tuple(hidden),
                   intruder_layout(cfg))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        if not self.collision_hidden:  # the paper's net: a dict without the head's keys
            del d["collision_hidden"], d["collision_beta"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PolicySpec:
        return cls(int(d["obs_dim"]), int(d["n_actions"]), tuple(int(h) for h in d["hidden"]),
                   str(d.get("layout", "")), int(d.get("collision_hidden", 0)),
                   float(d.get("collision_beta", 0.0)))


def _frame(cfg: WorldConfig) -> str:
    """The layout strings' mark of a sensed frame other than the paper's absolute one, so that
    a policy trained on relative offsets is refused in an absolute world and back (checkpoints
    of the absolute frame keep their strings)."""
    return "" if cfg.sensed_frame == "absolute" else f",frame={cfg.sensed_frame}"


def collector_layout(cfg: WorldConfig) -> str:
    return (f"collector/v1:id_bits={cfg.id_bits},sensed={cfg.max_sensed}x{SENSED_WIDTH},"
            f"center={int(cfg.knows_center)}{_frame(cfg)}")


def intruder_layout(cfg: WorldConfig) -> str:
    return f"intruder/v1:sensed={cfg.max_sensed}x{SENSED_WIDTH}{_frame(cfg)}"


def init_params(spec: PolicySpec, k: int = 1, seed: int | None = None,
                generator: torch.Generator | None = None) -> Params:
    """K independent initialisations, as ``torch.nn.Linear`` draws them
    (U(−1/√fan_in, 1/√fan_in) for weights and biases).  The collision head, if the spec has
    one, has its hidden layer drawn the same way *after* the policy's layers (so those are the
    same draws with and without the head) and its output layer at zero: c = 0 for every action,
    a uniform penalty that leaves the initial policy exactly as it is (a random output layer
    gave β = 50 a deterministic policy steered by the head's noise); ``cbeta`` is β."""
    g = generator if generator is not None else torch.Generator().manual_seed(
        0 if seed is None else int(seed))
    sizes = (spec.obs_dim, *spec.hidden, spec.n_actions)
    if len(sizes) != 4:
        raise ValueError(f"the paper's net has two hidden layers, got hidden={spec.hidden}")
    p: Params = {}
    for i, (fi, fo) in enumerate(zip(sizes[:-1], sizes[1:]), start=1):
        bound = 1.0 / math.sqrt(fi)
        p[f"w{i}"] = (torch.rand(k, fi, fo, generator=g) * 2 - 1) * bound
        p[f"b{i}"] = (torch.rand(k, 1, fo, generator=g) * 2 - 1) * bound
    if spec.collision_hidden:
        D, H, A = spec.obs_dim, spec.collision_hidden, spec.n_actions
        bound = 1.0 / math.sqrt(D)
        p["c1"] = (torch.rand(k, D, H, generator=g) * 2 - 1) * bound
        p["cb1"] = (torch.rand(k, 1, H, generator=g) * 2 - 1) * bound
        p["c2"], p["cb2"] = torch.zeros(k, H, A), torch.zeros(k, 1, A)
        p["cbeta"] = torch.full((k, 1, 1), float(spec.collision_beta))
    return p


def collision_logits(params: Params, obs: torch.Tensor) -> torch.Tensor:
    """The collision head: ``obs [K, M, D]`` → collision logits ``c [K, M, A]`` (σ(c_a): the
    predicted probability that action a collides in this slot), with autograd."""
    h = torch.baddbmm(params["cb1"], obs, params["c1"]).relu_()
    return torch.baddbmm(params["cb2"], h, params["c2"])


def logits(params: Params, obs: torch.Tensor,
           out: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """``obs [K, M, D]`` → action logits ``[K, M, A]``; copy k reads ``obs[k]``.

    The ReLUs run in place on the matmuls' fresh outputs (autograd keeps what it needs: a
    ReLU's own output), which spares two allocations of the loss's largest tensors
    (``[K, M·T, 50]`` there): a REINFORCE update measured 6-9 % faster, same numbers.
    ``out``: three buffers (the two hidden layers' and the logits') to write into, without
    autograd (the rollout's :class:`Actor`); the values are the same.
    With a collision head (``c1`` in ``params``) the logits are ``h − β·softplus(c)``, c
    detached (module docstring); without one they are the paper's net's, the same operations
    as a net that has no head."""
    h1, h2, lg = out if out is not None else (None, None, None)
    h = torch.baddbmm(params["b1"], obs, params["w1"], out=h1).relu_()
    h = torch.baddbmm(params["b2"], h, params["w2"], out=h2).relu_()
    return output_logits(params, h, obs, lg)


def output_logits(params: Params, h: torch.Tensor, obs: torch.Tensor,
                  out: torch.Tensor | None = None) -> torch.Tensor:
    """The last layer of :func:`logits` on the second hidden layer ``h [K, M, H2]`` (with the
    collision head's penalty on ``obs`` when there is one); ``out``: a buffer to write into,
    without autograd."""
    lg = torch.baddbmm(params["b3"], h, params["w3"], out=out)
    if "c1" not in params:
        return lg
    with torch.no_grad():
        pen = torch.nn.functional.softplus(collision_logits(params, obs)).mul_(params["cbeta"])
    return lg.sub_(pen) if out is not None else lg - pen


def risky_actions(params: Params, obs: torch.Tensor, threshold: float) -> torch.Tensor:
    """The hard mask of the collision head: ``[K, M, A]`` bool, True for the actions whose
    predicted collision probability σ(c_a(o)) exceeds ``threshold``, except that where it
    would remove every action of a row the actions of that row's least predicted risk stay
    (so a masked policy always has an action: the mask never removes every action).  Without
    a head (no ``c1`` in ``params``) nothing is removed."""
    if "c1" not in params:
        return torch.zeros((*obs.shape[:-1], params["w3"].shape[-1]), dtype=torch.bool)
    risk = torch.sigmoid(collision_logits(params, obs))
    out = risk > threshold
    least = risk == risk.amin(-1, keepdim=True)
    return out & ~(out.all(-1, keepdim=True) & least)


def check_mask(threshold: float | None) -> float | None:
    """``threshold`` if it is a hard-mask threshold (a probability in (0, 1]; ``None``: no
    mask), else a one-line error naming it."""
    if threshold is None:
        return None
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) \
            or not 0 < threshold <= 1:
        raise ValueError(f"collision mask threshold must be a probability in (0, 1], "
                         f"got {threshold!r}")
    return float(threshold)


def sample_actions(lg: torch.Tensor, generator: torch.Generator | None,
                   greedy: bool = False, noise: torch.Tensor | None = None) -> torch.Tensor:
    """One action per row of the logits ``lg [..., A]``: the most probable one (``greedy``,
    the paper's evaluation, §III.E) or a draw from ``softmax(lg)`` by the Gumbel-max trick,
    ``argmax(lg + G)`` with ``G = −log(−log U)``, ``U ~ U(0, 1)`` from ``generator`` (one
    uniform per logit, clamped to [1e-12, 1] so that the logarithms stay finite).  Every
    sampled action of the package (the rollout, ``TorchPolicy``) is drawn here.

    ``noise``: a float32 buffer shaped like ``lg`` to draw U into and overwrite (the rollout's
    :class:`Actor` reuses one every slot); the actions are the same with or without it."""
    if greedy:
        return lg.argmax(-1)
    if noise is None:
        u = torch.rand(lg.shape, generator=generator)
    else:
        u = torch.rand(lg.shape, generator=generator, out=noise)
    u.clamp_(1e-12, 1.0).log_().neg_().log_()  # log(−log U), in place: the same values
    return torch.sub(lg, u, out=u).argmax(-1)


class GumbelNoise:
    """The values ``u = log(−log U)`` that ``sample_actions`` subtracts from the logits, drawn
    from one torch generator: ``take(n)`` gives the next ``n`` of them, exactly the values n
    successive ``sample_actions`` draws of the same sizes would use (torch's uniform stream is
    sequential, and clamp, ``log_``, ``neg_``, ``log_`` are elementwise: the same values at
    any offset of any size of tensor, tested).

    Args:
        generator: the generator drawn from (``None``: torch's default one).
        ahead: draw at least this many values at a time (0: exactly what each ``take`` asks):
            a rollout, which owns its generator and asks the same sizes every slot, draws
            several slots' noise in one call instead of five small calls per slot.  Values
            drawn ahead and never taken are lost, so a generator read ahead must not be drawn
            from by anything else.
    """

    def __init__(self, generator: torch.Generator | None, ahead: int = 0) -> None:
        self.generator, self.ahead = generator, int(ahead)
        self._buf, self._i = np.empty(0, np.float32), 0

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` values, float32 ``[n]`` (a view: valid until the next ``take``)."""
        i, buf = self._i, self._buf
        if i + n > len(buf):
            fresh = torch.rand(max(n - (len(buf) - i), self.ahead), generator=self.generator)
            fresh.clamp_(1e-12, 1.0).log_().neg_().log_()  # as sample_actions does, in place
            buf = np.concatenate([buf[i:], fresh.numpy()]) if i < len(buf) else fresh.numpy()
            self._buf, i = buf, 0
        self._i = i + n
        return buf[i:i + n]


class Actor:
    """The rollout's actions from stacked parameters: ``actor(obs [K, M, D]) -> [K, M]``, the
    same as ``sample_actions(logits(params, obs), generator, greedy)`` bit for bit, computed
    without autograd into buffers allocated once per observation shape, with the Gumbel noise
    of a :class:`GumbelNoise` and the argmax of ``agents._kernels`` (IEEE subtraction,
    torch's argmax) in one compiled pass over the rows: the rollout calls it every slot, where
    torch's per-call costs (dispatch, allocation, conversions) are as large as the small
    matmuls themselves.  :meth:`act` is the same on numpy arrays (what the rollout holds).

    ``live`` [K, M]: the actions of these rows only (the agents still flying: a trained
    policy's episodes end long before the longest); the other rows get some valid action,
    never used.  The two hidden layers of the live rows are then ``agents._kernels.hidden``
    (a fused multiply-add chain in input order, then the bias: what MKL's gemm computes at
    these sizes on AVX2), used for an observation shape only after it gave torch's own bits
    on the first observation of that shape and on random inputs (``_hidden_matches``),
    torch's matmuls on every row otherwise.

    Args:
        params: stacked parameters (K copies, detached, e.g. expanded from one).
        generator: the torch generator of the samples (``sample_actions``).
        greedy: the most probable action instead of a sample.
        noise: the :class:`GumbelNoise` to draw from instead of a private one on
            ``generator`` (the rollout's actors share one, read ahead; sharing keeps their
            draws in the order of their calls).
        collision_mask: the collision head's hard mask (:func:`risky_actions`): actions whose
            predicted collision probability exceeds it are never taken (``None``: no mask; a
            threshold needs a head in ``params``).
    """

    def __init__(self, params: Params, generator: torch.Generator | None,
                 greedy: bool = False, noise: GumbelNoise | None = None,
                 collision_mask: float | None = None) -> None:
        self.params, self.generator, self.greedy = params, generator, greedy
        self.noise = None if greedy else (noise if noise is not None else GumbelNoise(generator))
        self.mask = _head_mask(params, collision_mask)
        self._shapes: dict[tuple[int, ...], _Buffers] = {}
        self._np = tuple(params[n].detach().numpy() for n in ("w1", "b1", "w2", "b2")) \
            if all(params[n].dtype == torch.float32 for n in PARAM_NAMES) else None

    def __call__(self, obs: torch.Tensor, live: np.ndarray | None = None) -> torch.Tensor:
        K, M = obs.shape[:2]
        return torch.from_numpy(self.act(obs.detach().numpy(), live)).view(K, M)

    def act(self, obs: np.ndarray, live: np.ndarray | None = None) -> np.ndarray:
        """``obs`` [K, M, D] float32 → ``[K·M]`` int64 actions (``live``: see the class)."""
        buf = self._shapes.get(obs.shape)
        if buf is None:
            buf = self._shapes[obs.shape] = _Buffers(self.params, obs)
        if torch.is_inference_mode_enabled():  # the rollout's loop runs in inference mode
            self._logits(obs, live, buf)
        else:
            with torch.inference_mode():
                self._logits(obs, live, buf)
        if self.mask is not None:
            with torch.inference_mode():
                buf.layers[2].masked_fill_(
                    risky_actions(self.params, torch.from_numpy(obs), self.mask), -math.inf)
        out = np.empty(len(buf.flat), np.int64)
        if self.greedy:
            _kernels.argmax(buf.flat, out)
        else:
            _kernels.gumbel_argmax(buf.flat, self.noise.take(buf.flat.size).reshape(
                buf.flat.shape), out)
        return out

    def _logits(self, obs: np.ndarray, live: np.ndarray | None, buf: _Buffers) -> None:
        """The logits into ``buf.layers[2]`` (``buf.flat``)."""
        o = torch.from_numpy(obs)
        if live is not None and buf.hidden is None:
            buf.hidden = _hidden_matches(self, o)
        if live is None or not buf.hidden:
            logits(self.params, o, out=buf.layers)
            return
        _kernels.hidden(obs, live, *self._np, buf.h2)
        output_logits(self.params, buf.layers[1], o, buf.layers[2])


class _Buffers:
    """An :class:`Actor`'s buffers for one observation shape: the two hidden layers' and the
    logits' (torch), the logits as ``[K·M, A]`` numpy rows, and whether the compiled hidden
    layers give torch's bits here (None: not decided yet)."""

    def __init__(self, params: Params, obs: np.ndarray) -> None:
        K, M = obs.shape[:2]
        self.layers = tuple(torch.empty(K, M, params[f"w{i}"].shape[-1]) for i in (1, 2, 3))
        self.h2 = self.layers[1].numpy()
        self.flat = self.layers[2].numpy().reshape(K * M, -1)
        self.hidden: bool | None = None


_HIDDEN_MATCHES: dict[tuple, bool] = {}
"""Whether ``agents._kernels.hidden`` gave torch's bits, by shape (``_hidden_matches``)."""


def _hidden_matches(actor: Actor, obs: torch.Tensor) -> bool:
    """Whether the compiled hidden layers compute torch's values for ``actor``'s parameters'
    and ``obs``'s shapes (strides, torch threads): decided once per shape, every output of
    both compared bit for bit on ``obs`` and on random inputs of its shape."""
    p = actor.params
    key = (tuple(obs.shape), tuple(obs.stride()), torch.get_num_threads(),
           *((tuple(p[n].shape), tuple(p[n].stride())) for n in ("w1", "b1", "w2", "b2")))
    ok = _HIDDEN_MATCHES.get(key)
    if ok is None:
        ok = actor._np is not None and obs.dtype == torch.float32
        rand = torch.randn(obs.shape, generator=torch.Generator().manual_seed(0))
        for x in (obs, rand) if ok else ():  # random inputs too: sums of many products
            ref = torch.baddbmm(p["b2"], torch.baddbmm(p["b1"], x, p["w1"]).relu_(),
                                p["w2"]).relu_().numpy()
            got = np.empty_like(ref)
            _kernels.hidden(x.numpy(), np.ones(ref.shape[:2], bool), *actor._np, got)
            ok = ok and bool(np.array_equal(got, ref, equal_nan=True))
        _HIDDEN_MATCHES[key] = ok
    return ok


def _head_mask(params: Params, mask: float | None) -> float | None:
    """A checked hard-mask threshold for ``params`` (which must then hold a head)."""
    mask = check_mask(mask)
    if mask is not None and "c1" not in params:
        raise ValueError(f"collision mask threshold {mask!r} needs a collision head "
                         f"(collision_hidden > 0)")
    return mask


def n_copies(params: Params) -> int:
    return int(params["w1"].shape[0])


def repeat_params(params: Params, k: int) -> Params:
    """K copies of a single (K = 1) initialisation φ, as fresh leaf tensors."""
    if n_copies(params) != 1:
        raise ValueError(f"repeat_params expects one copy, got {n_copies(params)}")
    return {n: v.detach().expand(k, *v.shape[1:]).clone() for n, v in params.items()}


def select(params: Params, i: int) -> Params:
    """Copy ``i`` as a K = 1 parameter set."""
    return {n: v[i:i + 1].detach().clone() for n, v in params.items()}


def leaf(params: Params) -> Params:
    """Detached copies that require grad (the parameters an optimiser updates)."""
    return {n: v.detach().clone().requires_grad_(True) for n, v in params.items()}


def check_params(params: Params, spec: PolicySpec) -> None:
    """Raise a clear error if ``params`` do not fit ``spec``: a missing or misshapen tensor, a
    tensor the spec does not have (e.g. a collision head for a spec without one), or a stored
    β other than the spec's."""
    D, A, H = spec.obs_dim, spec.n_actions, spec.collision_hidden
    sizes = (D, *spec.hidden, A)
    want = {}
    for i, (fi, fo) in enumerate(zip(sizes[:-1], sizes[1:]), start=1):
        want.update({f"w{i}": (fi, fo), f"b{i}": (1, fo)})
    if H:
        want.update(c1=(D, H), cb1=(1, H), c2=(H, A), cb2=(1, A), cbeta=(1, 1))
    for name, shape in want.items():
        if name not in params:
            raise ValueError(f"parameter {name!r} missing")
        if tuple(params[name].shape[1:]) != shape:
            raise ValueError(f"parameter {name} has shape {tuple(params[name].shape[1:])}, "
                             f"expected {shape} for {spec}")
    extra = sorted(set(params) - set(want))
    if extra:
        raise ValueError(f"parameters {extra} are not in {spec} (collision_hidden = {H})")
    if H and not bool((params["cbeta"] == torch.tensor(spec.collision_beta,
                                                       dtype=params["cbeta"].dtype)).all()):
        raise ValueError(f"parameter cbeta holds {params['cbeta'].flatten()[:3].tolist()}, "
                         f"expected the spec's collision_beta = {spec.collision_beta}")


class TorchPolicy:
    """One copy of the network as a ``Policy``: ``act(obs [B, D], rng) -> [B]``.

    Args:
        params: K = 1 parameters.
        spec: the policy's spec (checked against ``params``).
        greedy: take the most probable action (the paper's evaluation, §III.E); else sample
            with ``sample_actions`` (Gumbel-max), from a torch generator seeded by one draw of
            the caller's ``rng`` per call.
        collision_mask: the collision head's hard mask threshold, as :class:`Actor`'s.
    """

    def __init__(self, params: Params, spec: PolicySpec, greedy: bool = True,
                 collision_mask: float | None = None) -> None:
        check_params(params, spec)
        if n_copies(params) != 1:
            raise ValueError("TorchPolicy plays one copy; use agents.policy.select(params, i)")
        self.params = {n: v.detach() for n, v in params.items()}
        self.spec = spec
        self.greedy = greedy
        self.mask = _head_mask(self.params, collision_mask)

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        x = torch.as_tensor(np.ascontiguousarray(obs), dtype=torch.float32)
        if x.ndim != 2 or x.shape[1] != self.spec.obs_dim:
            raise ValueError(f"expected observations [B, {self.spec.obs_dim}], "
                             f"got {tuple(x.shape)}")
        lg = logits(self.params, x[None])
        if self.mask is not None:
            lg = lg.masked_fill(risky_actions(self.params, x[None], self.mask), -math.inf)
        lg = lg[0]
        gen = None if self.greedy else torch.Generator().manual_seed(int(rng.integers(2 ** 62)))
        return sample_actions(lg, gen, self.greedy).numpy().astype(np.int64)
