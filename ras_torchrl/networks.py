"""Actors and critics of the max-min game as TensorDict modules (keys of TorchRL's PettingZoo layout).

- control actor ``pi_u``: ``("control", "observation") -> ("control", "action")``
- disturbance actor ``pi_d``: ``("disturbance", "observation") -> ("disturbance", "action")``
- critic, ``critic="q"``: ``Q(x, u, d) -> "state_action_value"``;
  ``critic="value"``: ``V(x) -> "state_value"`` (paper Algorithm 1, targets through ``f``).
  With ``ensemble = n > 1`` the critic holds ``n`` independent members, outputs all of them
  (``[..., n]``), and the stage's value is their minimum (:func:`combine_members`): a state is
  claimed only where every member agrees (twin critics for ``n = 2``). With ``asinh_scale = c > 0``
  each member has two heads: the set's value, learned as ``asinh(W / c)`` and output as ``W``
  (:class:`AsinhScale`), and a plain value for the actors (the first head of :meth:`_Critic.heads`).

Every network sees the state through :class:`StateFeatures`: coordinates scaled by the
problem's sampling box to about [-1, 1], angles as (cos, sin).
"""

from __future__ import annotations

import functools

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ValueOperator

from envs import Problem

ACTIVATIONS = {"relu": nn.ReLU, "silu": nn.SiLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU, "elu": nn.ELU}
CRITICS = ("q", "value")
CONTROL_OBS, CONTROL_ACTION = ("control", "observation"), ("control", "action")
DISTURBANCE_OBS, DISTURBANCE_ACTION = ("disturbance", "observation"), ("disturbance", "action")


class StateFeatures(nn.Module):
    """``x -> [(x - mid) / half_width (non-angle dims), cos(angle), sin(angle)]``."""

    def __init__(self, problem: Problem):
        super().__init__()
        low, high = problem.sample_low, problem.sample_high
        angles = list(problem.angle_dims)
        linear = [i for i in range(problem.state_dim) if i not in angles]
        self.register_buffer("linear", torch.tensor(linear, dtype=torch.long), persistent=False)
        self.register_buffer("angles", torch.tensor(angles, dtype=torch.long), persistent=False)
        self.register_buffer("mid", ((high + low) / 2)[linear], persistent=False)
        self.register_buffer("half_width", ((high - low) / 2)[linear], persistent=False)
        self.out_features = len(linear) + 2 * len(angles)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = (x.index_select(-1, self.linear) - self.mid) / self.half_width
        if self.angles.numel() == 0:
            return z
        a = x.index_select(-1, self.angles)
        return torch.cat((z, torch.cos(a), torch.sin(a)), dim=-1)


class BoxScale(nn.Module):
    """Affine map between a box ``[low, high]`` and ``[-1, 1]``."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        self.register_buffer("mid", (high + low) / 2, persistent=False)
        self.register_buffer("half_width", (high - low) / 2, persistent=False)

    def to_unit(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self.mid) / self.half_width

    def from_unit(self, z: torch.Tensor) -> torch.Tensor:
        return self.mid + self.half_width * z


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers at once: ``[n, B, in] -> [n, B, out]`` (one batched matmul);
    each member is initialised like ``nn.Linear``."""

    def __init__(self, in_features: int, out_features: int, bias: bool = True, *, n: int):
        super().__init__()
        members = [nn.Linear(in_features, out_features) for _ in range(n)]
        self.weight = nn.Parameter(torch.stack([m.weight.detach().T for m in members]))
        self.bias = nn.Parameter(torch.stack([m.bias.detach()[None] for m in members]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def mlp(in_features: int, out_features: int, hidden: list[int], activation: str, ensemble: int = 1) -> MLP:
    """TorchRL's ``MLP``; with ``ensemble = n > 1``, ``n`` independent ones mapping
    ``[n, B, in] -> [n, B, out]``."""
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=[int(w) for w in hidden],
        activation_class=ACTIVATIONS[activation],
        layer_class=nn.Linear if ensemble == 1 else functools.partial(EnsembleLinear, n=ensemble),
    )


def critic_members(net: nn.Module, z: torch.Tensor, ensemble: int) -> torch.Tensor:
    """The ``ensemble`` members' outputs at features ``z [..., k]``, shape ``[..., ensemble, heads]``."""
    if ensemble == 1:
        return net(z).unsqueeze(-2)
    batch = z.shape[:-1]
    w = net(z.reshape(1, -1, z.shape[-1]).expand(ensemble, -1, -1))  # [n, B, heads]
    return w.transpose(0, 1).reshape(*batch, ensemble, w.shape[-1])


def combine_members(w: torch.Tensor) -> torch.Tensor:
    """The conservative value of a critic ensemble ``[..., n] -> [..., 1]``: the lowest member."""
    return w if w.shape[-1] == 1 else w.amin(-1, keepdim=True)


class Actor(nn.Module):
    """Deterministic policy ``x -> a`` in the action box (tanh squashing)."""

    def __init__(self, problem: Problem, low, high, hidden: list[int], activation: str):
        super().__init__()
        self.features = StateFeatures(problem)
        self.scale = BoxScale(low, high)
        self.net = mlp(self.features.out_features, low.numel(), hidden, activation)

    def preactivation(self, x: torch.Tensor) -> torch.Tensor:
        """The action before the tanh, in the unit box's coordinates."""
        return self.net(self.features(x))

    def squash(self, z: torch.Tensor) -> torch.Tensor:
        """The action in the box of a pre-activation ``z``."""
        return self.scale.from_unit(torch.tanh(z))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.squash(self.preactivation(x))


def saturation_penalty(z: torch.Tensor, bound: float) -> torch.Tensor:
    """``sum_i relu(|z_i| - bound)^2`` per row of pre-activations ``z`` (``algo.optim.saturation_bound``):
    a tanh actor whose pre-activation runs far past the box's edge has no gradient left (``tanh'(20)``
    is ``1e-17``, below the optimiser's epsilon), and stays at that corner whatever the critic says."""
    return torch.relu(z.abs() - bound).square().sum(-1)


def constant_output(net: nn.Sequential, *values: float) -> nn.Sequential:
    """Start the critic's outputs at ``values`` everywhere (last layer: zero weights, one bias per
    output; default 0).

    Value iteration from above converges to the greatest fixed point, the right one for the
    margin form of stage H (see :mod:`ras_torchrl.targets`)."""
    nn.init.zeros_(net[-1].weight)
    with torch.no_grad():
        net[-1].bias[...] = torch.tensor([float(v) for v in values] or [0.0])
    return net


class AsinhScale(nn.Module):
    """A critic's output layer when it learns ``w = asinh(W / c)`` instead of ``W``: ``W = c sinh(w)``.

    Odd and increasing, so ``{W > 0} = {w > 0}``; its slope at 0 is ``1 / c``, so a regression in
    ``w`` (``inverse``) resolves values of size ``c`` near the sets' boundaries as finely as values
    of size 1 (``c = 0``: ``W = w``, no transform).
    """

    def __init__(self, scale: float = 0.0):
        super().__init__()
        self.scale = float(scale)

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        return w if not self.scale else self.scale * torch.sinh(w)

    def inverse(self, value: torch.Tensor) -> torch.Tensor:
        """``w = asinh(W / c)``, the space the critic is regressed in."""
        return value if not self.scale else torch.asinh(value / self.scale)


class _Critic(nn.Module):
    """What both critics share: the state features, ``ensemble`` MLP members over them and
    ``n_extra`` more inputs, starting at ``init_value``, and the output scale.

    With ``asinh_scale > 0`` every member has two heads: the set's value ``W = c sinh(w)``
    (``forward``, the last of :meth:`heads`) and a plain value for the actors (the first): the
    actors need the value's slope away from the boundary, where ``W = c sinh(w)`` multiplies an
    error in ``w`` by about ``|W| / c``. Without it, one head serves both.
    """

    def __init__(
        self,
        problem: Problem,
        n_extra: int,
        hidden: list[int],
        activation: str,
        init_value: float = 0.0,
        ensemble: int = 1,
        asinh_scale: float = 0.0,
    ):
        super().__init__()
        self.features = StateFeatures(problem)
        self.ensemble = ensemble
        self.output = AsinhScale(asinh_scale)
        init = float(self.output.inverse(torch.tensor(float(init_value))))
        heads = (init_value, init) if asinh_scale > 0 else (init,)
        net = mlp(self.features.out_features + n_extra, len(heads), hidden, activation, ensemble)
        self.net = constant_output(net, *heads)

    def _inputs(self, *args) -> torch.Tensor:
        raise NotImplementedError

    def heads(self, *args) -> torch.Tensor:
        """Every member's heads from one pass, ``[..., ensemble, heads]``: ``(the actors' value, W)``
        with two heads, ``W`` with one (the last head is always the set's value)."""
        w = critic_members(self.net, self._inputs(*args), self.ensemble)
        if w.shape[-1] == 1:
            return self.output(w)
        return torch.stack((w[..., 0], self.output(w[..., 1])), dim=-1)

    def forward(self, *args) -> torch.Tensor:
        """The set's value, every member: ``[..., ensemble]``."""
        return self.heads(*args)[..., -1]


class QCritic(_Critic):
    """``Q(x, u, d)`` of the game, actions scaled to [-1, 1]; ``[..., ensemble]`` members."""

    def __init__(self, problem: Problem, *args, **kwargs):
        super().__init__(problem, problem.control_dim + problem.disturbance_dim, *args, **kwargs)
        self.u_scale = BoxScale(problem.control_low, problem.control_high)
        self.d_scale = BoxScale(problem.disturbance_low, problem.disturbance_high)

    def _inputs(self, x, u, d):
        return torch.cat((self.features(x), self.u_scale.to_unit(u), self.d_scale.to_unit(d)), dim=-1)


class ValueCritic(_Critic):
    """State value ``V(x)`` (the paper's Algorithm 1); ``[..., ensemble]`` members."""

    def __init__(self, problem: Problem, *args, **kwargs):
        super().__init__(problem, 0, *args, **kwargs)

    def _inputs(self, x):
        return self.features(x)


def make_control_actor(problem: Problem, hidden: list[int], activation: str) -> TensorDictModule:
    net = Actor(problem, problem.control_low, problem.control_high, hidden, activation)
    return TensorDictModule(net, in_keys=[CONTROL_OBS], out_keys=[CONTROL_ACTION])


def make_disturbance_actor(problem: Problem, hidden: list[int], activation: str) -> TensorDictModule:
    net = Actor(problem, problem.disturbance_low, problem.disturbance_high, hidden, activation)
    return TensorDictModule(net, in_keys=[DISTURBANCE_OBS], out_keys=[DISTURBANCE_ACTION])


def make_critic(
    problem: Problem,
    critic: str,
    hidden: list[int],
    activation: str,
    init_value: float = 0.0,
    ensemble: int = 1,
    asinh_scale: float = 0.0,
) -> TensorDictModule:
    if critic == "q":
        return ValueOperator(
            QCritic(problem, hidden, activation, init_value, ensemble, asinh_scale),
            in_keys=[CONTROL_OBS, CONTROL_ACTION, DISTURBANCE_ACTION],
            out_keys=["state_action_value"],
        )
    if critic == "value":
        return ValueOperator(
            ValueCritic(problem, hidden, activation, init_value, ensemble, asinh_scale),
            in_keys=[CONTROL_OBS],
            out_keys=["state_value"],
        )
    raise ValueError(f"unknown critic {critic!r}; valid: {', '.join(CRITICS)}")


class StageValue(nn.Module):
    """The learned value of a stage at states ``x [..., n] -> [..., 1]``.

    ``critic="value"``: ``V(x)``; ``critic="q"``: ``Q(x, pi_u(x), pi_d(x))``; the lowest member of
    an ensemble (:func:`combine_members`).
    """

    def __init__(self, critic_type: str, critic: nn.Module, control: nn.Module, disturbance: nn.Module):
        super().__init__()
        self.critic_type = critic_type
        self.critic, self.control, self.disturbance = critic, control, disturbance

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.critic_type == "value":
            return combine_members(self.critic(x))
        return combine_members(self.critic(x, self.control(x), self.disturbance(x)))


def box_corners(low: torch.Tensor, high: torch.Tensor, most: int) -> torch.Tensor:
    """The ``2^m`` corners of the box ``[low, high]``, ``[2^m, m]``, if there are at most ``most``;
    else none, ``[0, m]``."""
    m = low.numel()
    if 2**m > most:
        return low.new_zeros(0, m)
    pairs = [torch.stack((lo, hi)) for lo, hi in zip(low, high)]
    return torch.cartesian_prod(*pairs).reshape(-1, m)


#: rows per critic call in :func:`candidate_game` on a CPU: the candidates' next states go through the
#: critic in batches that stay in its cache (benchmarks/inference_rate.py --corners)
CHUNK = 1024


def candidate_game(problem: Problem, value, x, u, d, control_corners, disturbance_corners):
    """The finite game of a one-step lookahead at ``x`` (``[..., n]``): the control candidates
    ``cu`` (``[nu, ..., m_u]``: the actor's ``u``, then ``control_corners``) and ``value(f(x, cu,
    cd))`` for every pair with the disturbance candidates (``d``, then ``disturbance_corners``),
    ``[nu, nd, ..., k]``, in one batched call of ``value``. ``max_u min_d`` over it is the grid
    solver's backup over these actions."""
    shape, n = x.shape[:-1], x.shape[-1]
    x, u, d = x.reshape(-1, n), u.reshape(-1, u.shape[-1]), d.reshape(-1, d.shape[-1])
    b = x.shape[0]
    cu = torch.cat((u[None], control_corners[:, None].expand(-1, b, -1)))
    cd = torch.cat((d[None], disturbance_corners[:, None].expand(-1, b, -1)))
    nu, nd = cu.shape[0], cd.shape[0]
    nxt = problem.step(
        x.expand(nu, nd, b, n), cu[:, None].expand(-1, nd, -1, -1), cd[None].expand(nu, -1, -1, -1)
    )
    flat = nxt.reshape(nu * nd * b, n)
    one_call = torch.compiler.is_compiling() or torch.compiler.is_exporting() or flat.device.type != "cpu"
    if one_call or len(flat) <= CHUNK:
        w = value(flat)  # a traced graph keeps its batch dynamic, and a GPU takes the batch whole
    else:
        w = torch.cat([value(c) for c in flat.split(CHUNK)])
    return cu.reshape(nu, *shape, -1), w.reshape(nu, nd, *shape, -1)


class StageNetworks(nn.Module):
    """The three networks of one stage, built from a plain config dict (stored in checkpoints).

    ``config``: ``critic`` (``"q"`` | ``"value"``), ``actor_hidden``, ``critic_hidden``, ``activation``,
    ``ensemble`` (critic members, default 1), ``asinh_scale`` (:class:`AsinhScale`, default 0).
    ``init_value``: the critic's initial constant output (weights are then trained or loaded).
    """

    def __init__(self, problem: Problem, config: dict, init_value: float = 0.0):
        super().__init__()
        self.config = self.normalise(config)
        c = self.config
        self.problem = problem
        #: the corners of each box that join the actors' actions as candidates (``config["corners"]``)
        self.control_corners = box_corners(problem.control_low, problem.control_high, c["corners"])
        self.disturbance_corners = box_corners(
            problem.disturbance_low, problem.disturbance_high, c["corners"]
        )
        self.control = make_control_actor(problem, c["actor_hidden"], c["activation"])
        self.disturbance = make_disturbance_actor(problem, c["actor_hidden"], c["activation"])
        self.critic = make_critic(
            problem,
            c["critic"],
            c["critic_hidden"],
            c["activation"],
            init_value,
            ensemble=c["ensemble"],
            asinh_scale=c["asinh_scale"],
        )

    @staticmethod
    def normalise(config: dict) -> dict:
        """The plain-data network config (defaults filled in: checkpoints from before a key existed
        compare equal to today's)."""
        return {
            "critic": str(config["critic"]),
            "actor_hidden": [int(w) for w in config["actor_hidden"]],
            "critic_hidden": [int(w) for w in config["critic_hidden"]],
            "activation": str(config["activation"]),
            "ensemble": int(config.get("ensemble", 1)),
            "asinh_scale": float(config.get("asinh_scale", 0.0)),
            "corners": int(config.get("corners", 0)),
        }

    @property
    def critic_type(self) -> str:
        return self.config["critic"]

    @property
    def lookahead(self) -> bool:
        """Whether :meth:`control_policy` looks ahead over candidates (``corners``, a value critic)."""
        return self.critic_type == "value" and len(self.control_corners) + len(self.disturbance_corners) > 0

    def control_policy(self, x: torch.Tensor) -> torch.Tensor:
        """The stage's control: the actor's, or with ``corners`` (``critic="value"``) the candidate
        that wins ``max_u min_d W(f(x, u, d))`` over the actors' actions and the boxes' corners."""
        u = self.control.module(x)
        if not self.lookahead:
            return u
        cu, w = candidate_game(
            self.problem,
            lambda nxt: combine_members(self.critic.module.heads(nxt)[..., 0]),
            x,
            u,
            self.disturbance.module(x),
            self.control_corners.to(device=u.device, dtype=u.dtype),
            self.disturbance_corners.to(device=u.device, dtype=u.dtype),
        )
        w = w.amin(1)  # [nu, ..., 1]: each control candidate's worst case
        best, best_w = cu[0], w[0]
        for i in range(1, cu.shape[0]):  # ties keep the earlier candidate (the actor's first)
            best = torch.where(w[i] > best_w, cu[i], best)
            best_w = torch.maximum(w[i], best_w)
        return best

    def disturbance_policy(self, x: torch.Tensor) -> torch.Tensor:
        return self.disturbance.module(x)

    def with_corners(self, corners: int) -> StageNetworks:
        """A copy of these networks whose policy looks ahead over the boxes with at most
        ``corners`` corners (``config["corners"]``); evaluation mode, no gradients."""
        out = StageNetworks(self.problem, {**self.config, "corners": corners})
        out.load_state_dict(self.state_dict())
        return out.to(next(self.parameters()).device).eval().requires_grad_(False)

    def value(self) -> StageValue:
        """``x -> W(x)``: the stage's learned value function (H, V or V_RA)."""
        return StageValue(self.critic_type, self.critic.module, self.control.module, self.disturbance.module)

    @classmethod
    def from_checkpoint(cls, problem: Problem, ckpt: dict) -> StageNetworks:
        nets = cls(problem, ckpt["network_config"])
        nets.load_state_dict(ckpt["networks"])
        return nets.eval().requires_grad_(False)
