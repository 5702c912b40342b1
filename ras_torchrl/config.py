"""The configuration's schema and its one validation pass.

The yaml files under ``conf/`` hold the defaults and say what each key does; the dataclasses
below hold their types, registered in Hydra's ConfigStore and named first in each file's
``defaults`` list. Hydra then refuses, before any code runs and by its full key, a value of the
wrong type (``seed=abc``) or a key that does not exist (``algo.gama=0.9``). :func:`validate` checks
what a type cannot say (ranges, names, the device), once, before any work; the constructors that
the config feeds do not check it again.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from . import progress
from .budget import TimeBudget
from .export import check_formats
from .learner import stage_network
from .logger import WANDB_MODES
from .loss import LOSS_FUNCTIONS
from .networks import ACTIVATIONS, CRITICS
from .stages import STAGES
from .verification.arena import check_adversaries
from .verification.falsifier import GradientSettings


# ----------------------------------------------------------------- algo=ddpg (conf/algo/ddpg.yaml)
@dataclass
class NetworkConfig:
    actor_hidden: list[int] = MISSING
    critic_hidden: list[int] = MISSING
    activation: str = MISSING
    ensemble: int = MISSING
    asinh_scale: float = MISSING
    corners: int = MISSING


@dataclass
class StageNetworkConfig:
    """A stage's own network keys; ``None``: ``algo.network``'s."""

    actor_hidden: list[int] | None = None
    critic_hidden: list[int] | None = None
    activation: str | None = None
    ensemble: int | None = None
    asinh_scale: float | None = None
    corners: int | None = None


@dataclass
class StageConfig:
    updates: int = MISSING
    gamma: float | None = None
    batch_size: int = MISSING
    tau: float = MISSING
    episode_steps: int = MISSING
    target_fraction: float = MISSING
    uniform_fraction: float = 0.0
    uniform_pool: int = 1
    failure_share: float = 0.0
    disturbance_corners: int = 0
    retry_gammas: list[float] = field(default_factory=list)
    target_steps: int = 1
    value_floor: float | None = None
    network: StageNetworkConfig = field(default_factory=StageNetworkConfig)


@dataclass
class StagesConfig:
    H: StageConfig = MISSING
    V: StageConfig = MISSING
    RA: StageConfig = MISSING


@dataclass
class CriticLossConfig:
    loss_function: str = MISSING


@dataclass
class OptimConfig:
    critic_lr: float = MISSING
    actor_lr: float = MISSING
    actor_update_interval: int = MISSING
    max_grad_norm: float | None = MISSING
    saturation_bound: float | None = MISSING


@dataclass
class CollectorConfig:
    num_envs: int = MISSING
    frames_per_batch: int = MISSING
    updates_per_batch: int = MISSING
    init_random_frames: int = MISSING
    sigma: float = MISSING


@dataclass
class ReplayBufferConfig:
    size: int = MISSING


@dataclass
class StopConfig:
    patience: int | None = MISSING
    tolerance: float = MISSING
    min_updates: int = MISSING


@dataclass
class TrainConfig:
    log_interval: int = MISSING
    eval_interval: int = MISSING
    checkpoint_interval: int = MISSING
    stop: StopConfig = MISSING
    exact_resume: bool = MISSING


@dataclass
class DDPGConfig:
    name: str = "ddpg"
    critic: str = MISSING
    gamma: float = MISSING
    hg_threshold: float = MISSING
    reach_margin_form: bool = MISSING
    reach_scale: float = MISSING
    network: NetworkConfig = MISSING
    critic_loss: CriticLossConfig = MISSING
    compile: bool = MISSING
    optim: OptimConfig = MISSING
    collector: CollectorConfig = MISSING
    replay_buffer: ReplayBufferConfig = MISSING
    stages: StagesConfig = MISSING
    train: TrainConfig = MISSING


# ----------------------------------------------------------------- algo=tabular (conf/algo/tabular.yaml)
@dataclass
class ThreeDConfig:
    resolution: int | None = MISSING
    control_points: int | None = MISSING
    disturbance_points: int | None = MISSING


@dataclass
class TabularConfig:
    name: str = "tabular"
    resolution: int = MISSING
    control_points: int = MISSING
    disturbance_points: int = MISSING
    three_d: ThreeDConfig = MISSING
    gamma: float = MISSING
    tolerance: float = MISSING
    max_iterations: int = MISSING
    set_patience: int = MISSING
    device: str = MISSING
    clbf: bool = MISSING
    trajectory_start: list[float] | None = MISSING
    trajectory_steps: int = MISSING


# ----------------------------------------------------------------- env/ and logger/
@dataclass
class SliceConfig:
    dims: list[int] = MISSING
    point: list[float] | None = MISSING


@dataclass
class EnvConfig:
    name: str = MISSING
    overrides: dict[str, Any] = field(default_factory=dict)
    slice: SliceConfig | None = MISSING


@dataclass
class CustomEnvConfig(EnvConfig):
    problem: str | None = MISSING  #: ``<module>:<Class>``


@dataclass
class LoggerConfig:
    name: str = MISSING


@dataclass
class WandbConfig(LoggerConfig):
    mode: str = MISSING
    project: str = MISSING
    group: str | None = MISSING
    tags: list[str] = MISSING
    init: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------- conf/config.yaml
@dataclass
class BestResponseConfig:
    updates: int = MISSING
    batch_size: int | None = MISSING


@dataclass
class EvalConfig:
    grid: Any = MISSING  #: conf/algo/tabular.yaml (its schema: TabularConfig)
    n_inside: int = MISSING
    n_outside: int = MISSING
    steps: int = MISSING
    adversaries: list[str] = MISSING
    worst_case_samples: int = MISSING
    best_response: BestResponseConfig = MISSING
    gradient: GradientSettings = MISSING
    plot_counterexamples: int = MISSING
    train_states: int = MISSING
    train_steps: int | None = MISSING
    grid_reference: bool = MISSING
    policy_gap: int = MISSING


@dataclass
class BudgetConfig:
    minutes: float | None = MISSING
    shares: dict[str, float] = MISSING


@dataclass
class ExportConfig:
    formats: list[str] = MISSING
    check_states: int = MISSING
    tolerance: float = MISSING


@dataclass
class TubesConfig:
    starts: int = MISSING
    width: float = MISSING
    steps: int | None = MISSING
    max_generators: int = MISSING


@dataclass
class CertifyConfig:
    method: str = MISSING
    tubes: TubesConfig = MISSING
    cells: int = MISSING
    splits: int = MISSING
    max_rounds: int = MISSING
    action_margin: float = MISSING
    samples: int = MISSING
    max_dim: int = MISSING
    minutes: float | None = MISSING
    after_all: bool = MISSING


@dataclass
class RunConfig:
    env: Any = MISSING
    algo: Any = MISSING
    eval: EvalConfig = MISSING
    logger: Any = MISSING
    stage: str = MISSING
    seed: int = MISSING
    preset_env: str | None = MISSING
    device: str = MISSING
    threads: int | None = MISSING
    progress_bar: Any = MISSING  #: auto | true | false
    resume: bool = MISSING
    budget: BudgetConfig = MISSING
    h_checkpoint: str | None = MISSING
    v_checkpoint: str | None = MISSING
    ra_checkpoint: str | None = MISSING
    export: ExportConfig = MISSING
    certify: CertifyConfig = MISSING


#: ``(group, name) -> schema``: the names the yaml files' ``defaults`` lists use
SCHEMAS = {
    (None, "run_schema"): RunConfig,
    ("algo", "ddpg_schema"): DDPGConfig,
    ("algo", "tabular_schema"): TabularConfig,
    ("env", "env_schema"): EnvConfig,
    ("env", "custom_schema"): CustomEnvConfig,
    ("logger", "logger_schema"): LoggerConfig,
    ("logger", "wandb_schema"): WandbConfig,
}


def register() -> None:
    """The schemas in Hydra's ConfigStore (:data:`SCHEMAS`)."""
    cs = ConfigStore.instance()
    for (group, name), node in SCHEMAS.items():
        cs.store(group=group, name=name, node=node)


register()


def load_group(path) -> DictConfig:
    """A config group's yaml file (e.g. ``conf/algo/ddpg.yaml``) on its own, typed by the schema
    its ``defaults`` list names, as Hydra composes it: for scripts and tests that build a stage
    without a whole run's config."""
    node = OmegaConf.load(path)
    group = Path(path).parent.name
    names = [d for d in node.pop("defaults", []) if d != "_self_"]
    schema = [SCHEMAS[(group, n)] for n in names]
    return OmegaConf.merge(*(OmegaConf.structured(c) for c in schema), node)


# ----------------------------------------------------------------- the validation pass
#: the plans of ``stage=``: the steps each runs, in order
PLANS = {
    "H": ["H"],
    "V": ["V"],
    "RA": ["RA"],
    "all": ["H", "V", "RA", "eval", "export"],
    "eval": ["eval"],
    "export": ["export"],
    "certify": ["certify"],
}


def plan(cfg: DictConfig) -> list[str]:
    """The steps of ``stage=`` in order (``stage=all`` with ``certify.after_all``: and certify)."""
    return PLANS[cfg.stage] + (["certify"] if cfg.stage == "all" and cfg.certify.after_all else [])


def check_known_keys(node: Any, where: str = "") -> None:
    """Refuse a key the schema does not have: Hydra's ``+key=value`` adds one to any node."""
    if not isinstance(node, DictConfig):
        return
    schema = OmegaConf.get_type(node)
    if is_dataclass(schema):
        known = [f.name for f in fields(schema)]
        if unknown := set(node) - set(known):
            where = where or "the config"
            raise ValueError(f"{where}: unknown keys {sorted(unknown)}; valid: {', '.join(known)}")
    for key in node:
        check_known_keys(node._get_node(key), f"{where}.{key}" if where else str(key))


#: ``certify.method``: a grid of cells, tubes from start boxes, or the grid up to ``certify.max_dim``
CERTIFY_METHODS = ("auto", "grid", "tubes")


def certify_method(cfg: DictConfig, state_dim: int) -> str:
    """The certificate ``stage=certify`` computes for a problem of ``state_dim`` dimensions."""
    if cfg.certify.method != "auto":
        return cfg.certify.method
    return "grid" if state_dim <= cfg.certify.max_dim else "tubes"


def validate(cfg: DictConfig) -> None:
    """Fail before any work on the config errors a user can make on the command line (types and
    key names were checked by Hydra against the schema)."""
    check_known_keys(cfg)
    if cfg.stage not in PLANS:
        raise ValueError(f"unknown stage {cfg.stage!r}; valid: {', '.join(PLANS)}")
    progress.check(cfg.progress_bar)
    if cfg.get("threads") is not None and cfg.threads < 1:
        raise ValueError(f"threads must be a positive integer or null (torch's default), got {cfg.threads!r}")
    TimeBudget(cfg.budget.minutes, cfg.budget.shares, plan(cfg))  # its own checks
    if cfg.algo.name == "ddpg":
        validate_ddpg(cfg.algo)
    validate_eval(cfg.eval)
    check_formats(cfg.export.formats)
    _at_least({f"certify.{k}": cfg.certify[k] for k in ("cells", "max_rounds", "samples", "max_dim")}, 1)
    _at_least({f"certify.{k}": cfg.certify[k] for k in ("action_margin", "minutes", "splits")}, 0)
    if cfg.certify.method not in CERTIFY_METHODS:
        raise ValueError(f"certify.method must be one of {CERTIFY_METHODS}, got {cfg.certify.method!r}")
    _at_least({f"certify.tubes.{k}": cfg.certify.tubes[k] for k in ("starts", "steps", "max_generators")}, 1)
    if not cfg.certify.tubes.width > 0:
        raise ValueError(f"certify.tubes.width must be > 0, got {cfg.certify.tubes.width}")
    if cfg.export.check_states < 2 or not cfg.export.tolerance > 0:
        raise ValueError("export.check_states must be >= 2 and export.tolerance > 0")
    if cfg.logger.name == "wandb" and cfg.logger.mode not in WANDB_MODES:
        raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {cfg.logger.mode!r}")
    try:
        torch.device(cfg.device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be cpu, cuda or cuda:<index>, got {cfg.device!r}") from None
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("device=cuda requested but CUDA is not available; use device=cpu")


def _at_least(values: dict[str, Any], low: float) -> None:
    for key, value in values.items():
        if value is not None and value < low:
            raise ValueError(f"{key} must be >= {low}, got {value}")


def validate_ddpg(algo: DictConfig) -> None:
    """The ``algo:`` keys of ``algo=ddpg``: names, discounts, rates and sizes."""
    if algo.critic not in CRITICS:
        raise ValueError(f"unknown critic {algo.critic!r}; valid: {', '.join(CRITICS)}")
    if not 0.0 < algo.gamma < 1.0:
        raise ValueError(f"algo.gamma must be in (0, 1), got {algo.gamma}")
    if algo.critic_loss.loss_function not in LOSS_FUNCTIONS:
        raise ValueError(
            f"unknown algo.critic_loss.loss_function {algo.critic_loss.loss_function!r}; "
            f"valid: {', '.join(LOSS_FUNCTIONS)}"
        )
    if not algo.reach_scale > 0:
        raise ValueError(f"algo.reach_scale must be > 0, got {algo.reach_scale}")
    bound = algo.optim.saturation_bound
    if bound is not None and not bound > 0:
        raise ValueError(f"algo.optim.saturation_bound must be > 0 or null, got {bound}")
    stop = algo.train.stop
    _at_least({"algo.train.stop.patience": stop.patience}, 1)
    _at_least({f"algo.train.stop.{k}": stop[k] for k in ("tolerance", "min_updates")}, 0)
    collector = ("num_envs", "frames_per_batch", "updates_per_batch")
    _at_least({f"algo.collector.{k}": algo.collector[k] for k in collector}, 1)
    for name in STAGES:
        s = algo.stages[name]
        own = any(v is not None for v in s.network.values())
        where = f"algo.stages.{name}.network" if own else "algo.network"
        net = stage_network(algo, name)
        if net["activation"] not in ACTIVATIONS:
            raise ValueError(f"unknown activation {net['activation']!r}; valid: {', '.join(ACTIVATIONS)}")
        _at_least({f"{where}.ensemble": net["ensemble"]}, 1)
        _at_least({f"{where}.asinh_scale": net["asinh_scale"], f"{where}.corners": net["corners"]}, 0)
        _at_least({f"algo.stages.{name}.{k}": s[k] for k in ("updates", "episode_steps")}, 1)
        if not 0 <= s.target_fraction <= 1:
            raise ValueError(f"algo.stages.{name}.target_fraction must be in [0, 1], got {s.target_fraction}")
        fresh = round(s.uniform_fraction * s.batch_size)
        if not 0 <= s.uniform_fraction < 1 or (s.uniform_fraction and not 0 < fresh < s.batch_size):
            raise ValueError(
                f"algo.stages.{name}.uniform_fraction must be 0 or in (0, 1) with at least one fresh and "
                f"one replayed state in batches of {s.batch_size}, got {s.uniform_fraction}"
            )
        _at_least({f"algo.stages.{name}.uniform_pool": s.uniform_pool}, 1)
        if not 0 <= s.failure_share < 1:
            raise ValueError(f"algo.stages.{name}.failure_share must be in [0, 1), got {s.failure_share}")
        _at_least({f"algo.stages.{name}.disturbance_corners": s.disturbance_corners}, 0)
        _at_least({f"algo.stages.{name}.target_steps": s.target_steps}, 1)
        if s.get("value_floor") is not None and not s.value_floor > 0:
            raise ValueError(f"algo.stages.{name}.value_floor must be > 0 or null, got {s.value_floor}")
        if s.gamma is not None and not 0.0 < s.gamma < 1.0:
            raise ValueError(f"algo.stages.{name}.gamma must be in (0, 1) or null, got {s.gamma}")
        if not all(0.0 < g < 1.0 for g in s.retry_gammas):
            raise ValueError(
                f"algo.stages.{name}.retry_gammas must each be in (0, 1), got {list(s.retry_gammas)}"
            )
        if not 0.0 < s.tau <= 1.0:
            raise ValueError(f"algo.stages.{name}.tau must be in (0, 1], got {s.tau}")
        if not 1 <= s.batch_size <= algo.replay_buffer.size:
            raise ValueError(
                f"algo.stages.{name}.batch_size must be in [1, algo.replay_buffer.size], got {s.batch_size}"
            )


def validate_eval(e: DictConfig) -> None:
    """The ``eval:`` keys: adversary names, sample sizes and every adversary's budget."""
    check_adversaries(e.adversaries, "eval.adversaries")
    sizes = ("n_inside", "n_outside", "worst_case_samples", "plot_counterexamples", "policy_gap")
    _at_least({f"eval.{k}": e[k] for k in sizes}, 0)
    _at_least(
        {
            f"eval.{k}": OmegaConf.select(e, k)
            for k in (
                "steps",
                "best_response.updates",
                "best_response.batch_size",
                "gradient.iterations",
                "gradient.restarts",
                "gradient.patience",
                "gradient.batch",
                "gradient.final_steps",
                "gradient.horizon",
            )
        },
        1,
    )
    if e.gradient.final_steps > e.steps + 1:
        raise ValueError(f"eval.gradient.final_steps must be <= eval.steps + 1, got {e.gradient.final_steps}")
    for key in ("lr", "temperature"):
        if e.gradient[key] <= 0:
            raise ValueError(f"eval.gradient.{key} must be > 0, got {e.gradient[key]}")
