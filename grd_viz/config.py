"""The training configuration: one typed dataclass, a docstring per field.

Defaults follow the paper's Tables A2/A3 and the authors' code; where we chose, the field's
docstring says so. Every field is a ``grd-viz train`` flag (``--field-name``); the help text of a
flag is the field's docstring (read from this file's source, so it cannot drift).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import textwrap
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from grd_viz.errors import GrdVizError

#: Table A2: sparsity weights (lambda_1..lambda_5) = (s->r, a->r, s->s off-diagonal, s->s diagonal,
#: a->s), keyed by the task's name (the env id without its version).
SPARSITY_TABLE_A2: dict[str, tuple[float, float, float, float, float]] = {
    "Ant": (1e-5, 0.0, 1e-7, 1e-8, 1e-8),
    "HalfCheetah": (1e-5, 1e-5, 1e-5, 1e-6, 1e-5),
    "Walker2d": (1e-5, 1e-5, 1e-6, 1e-6, 1e-7),
    "Humanoid": (1e-5, 1e-8, 1e-5, 1e-7, 1e-8),
    "Reacher": (5e-7, 1e-8, 1e-8, 1e-8, 1e-8),
    "Swimmer": (1e-7, 1e-9, 1e-9, 0.0, 1e-9),
    "Hopper": (1e-6, 1e-6, 1e-6, 1e-7, 1e-6),
    "HumanoidStandup": (1e-5, 1e-4, 1e-6, 1e-7, 1e-7),
}
#: The absolute weights of a task outside Table A2 in a format-1 checkpoint without sparsity_scale
#: (grd_viz.store.checkpoint.migrate), and of the benchmarks' absolute forms: HalfCheetah's, and CausalChain's own.
DEFAULT_SPARSITY = SPARSITY_TABLE_A2["HalfCheetah"]
SYNTHETIC_SPARSITY = (1e-2, 3e-3, 3e-3, 1e-3, 3e-3)
#: A task outside Table A2: lambda_1, lambda_2 relative to the variance of L_rew's target over the
#: buffer's episodes (--sparsity-scale target), lambda_3..5 absolute on L_dyn's per-dim NLL. See
#: docs/design.md, "The default L_sp", for how they were chosen and on which envs they were checked.
RELATIVE_SPARSITY = (3e-4, 1e-4, 3e-3, 1e-3, 3e-3)


#: Env kwargs that set up rendering: a run renders nothing (a window would stop it), and the viewers
#: choose their own renderer.
RENDER_KWARGS = ("render_mode", "width", "height", "camera_id", "camera_name", "default_camera_config",
                 "visual_options", "max_geom")


def check_env_kwargs(kwargs: dict[str, Any], flag: str = "--env-kwargs") -> None:
    """Refuse kwargs no run should pass: rendering ones, and numbers that are not finite."""
    for k in kwargs:
        if k in RENDER_KWARGS:
            raise GrdVizError(f"{flag}: {k!r} sets up rendering, which a run does not do; leave it out "
                              f"(grd-viz replay renders an episode)")

    def finite(v, where):
        if isinstance(v, float) and not math.isfinite(v):
            raise GrdVizError(f"{flag}: {where} is {v}, not a finite number")
        if isinstance(v, dict):
            for k2, v2 in v.items():
                finite(v2, f"{where}.{k2}")
        if isinstance(v, list):
            for i, v2 in enumerate(v):
                finite(v2, f"{where}[{i}]")

    for k, v in kwargs.items():
        finite(v, repr(k))


def flag_of(field_name: str) -> str:
    """The ``grd-viz train`` flag of a config field: ``warmup_steps`` -> ``--warmup-steps``."""
    return "--" + field_name.replace("_", "-")


def task_name(env_id: str) -> str:
    """``'HalfCheetah-v5'`` -> ``'HalfCheetah'``; ``'pkg.mod:Foo-v1'`` -> ``'Foo'``."""
    name = env_id.split(":")[-1].split("/")[-1]
    return name.rsplit("-v", 1)[0]


def in_table_a2(env_id: str) -> bool:
    """Whether the paper tuned L_sp's weights for this task (Table A2)."""
    return task_name(env_id) in SPARSITY_TABLE_A2


def default_sparsity(env_id: str) -> tuple[float, float, float, float, float]:
    """lambda_1..5 of a run that does not set --sparsity: Table A2's for its task (absolute, the
    authors' form), else RELATIVE_SPARSITY (lambda_1, lambda_2 relative to the target's variance)."""
    name = task_name(env_id)
    if name in SPARSITY_TABLE_A2:
        return SPARSITY_TABLE_A2[name]
    return RELATIVE_SPARSITY


@dataclass(frozen=True)
class Sparsity:
    """L_sp as a run applies it, its 'auto' fields resolved for the task (``TrainConfig.sparsity_plan``)."""

    lambdas: tuple[float, float, float, float, float]
    form: str      # 'ce' or 'l1'
    reduce: str    # 'sum' or 'mean'
    gate: bool     # the authors' gate on L_rew and L_dyn
    relative: bool  # lambda_1, lambda_2 times the variance of L_rew's target over the buffer's episodes


#: Upper bounds of the size fields: far above any sensible run, low enough that a typo (or a file)
#: cannot make a run allocate the machine away before it fails.
LIMITS = {"hidden": 4096, "n_gaussians": 64, "batch_size": 65_536, "num_trajectories": 1024, "rrd_samples": 65_536,
          "policy_horizon": 64, "threads": 1024, "evidence_splits": 100, "updates_per_step": 1000,
          "eval_episodes": 10_000,
          "buffer_size": 1_000_000_000, "steps": 10_000_000_000, "max_episode_steps": 10_000_000}

Method = Literal["grd", "rrd", "rrd-unbiased", "ircr", "sac-delayed", "sac-dense"]
SparsityForm = Literal["ce", "l1"]
SparsityReduce = Literal["auto", "sum", "mean"]
SparsityScale = Literal["auto", "none", "target"]
MaskSampling = Literal["step", "batch"]
RewardLossForm = Literal["mean", "sum"]
RewardEdges = Literal["learned", "evidence"]
Device = Literal["auto", "cpu", "cuda"]
METHODS: tuple[str, ...] = typing.get_args(Method)


@dataclass
class TrainConfig:
    """Everything a GRD run needs. ``asdict`` of it goes into every checkpoint."""

    # --- the task -------------------------------------------------------------------------------
    env: str = "HalfCheetah-v5"
    """Gymnasium env id (Box observations and actions); ``module:Env-vN`` imports module first (only
    when the id is typed here, or the module is named with --env-module: never from a checkpoint)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gymnasium.make``, as JSON on the CLI (e.g. '{"ctrl_cost_weight": 0.1}')."""
    max_episode_steps: int = 0
    """Episode cut (truncation); 0 keeps the env's registered limit (1000 for MuJoCo v5, as the paper)."""
    method: Method = "grd"
    """Reward-redistribution method: grd (the paper's), rrd, rrd-unbiased, ircr, sac-delayed (SAC on the
    delayed reward: the floor), sac-dense (SAC on the dense reward: the oracle)."""
    seed: int = 0
    """Seed of torch, numpy and the environments; same seed + config = same checkpoint on the CPU."""

    # --- the schedule (Table A3: 3 epochs x 100 cycles x 100 iterations x 100 steps) ---------------
    steps: int = 200_000
    """Total environment steps of the run."""
    warmup_steps: int = 10_000
    """Uniform-random actions and no updates for this many steps (paper: 1e4)."""
    updates_per_step: float = 1.0
    """Gradient updates per environment step after warm-up (paper: 100 batches per 100 steps)."""
    eval_every: int = 10_000
    """Evaluate every this many steps (paper: every cycle = 100 x 100 steps)."""
    eval_episodes: int = 10
    """Deterministic evaluation episodes per evaluation (paper: 10)."""
    checkpoint_every: int = 10_000
    """Write the checkpoint every this many steps (and at the end, and on Ctrl-C)."""
    log_every: int = 1_000
    """Write a 'train' line to metrics.jsonl every this many steps."""

    # --- data -----------------------------------------------------------------------------------
    buffer_size: int = 1_000_000
    """Replay capacity in steps (paper: 1e6); preallocated, oldest episodes dropped when full."""
    batch_size: int = 256
    """N: transitions per update for L_dyn and SAC (paper: 256)."""
    num_trajectories: int = 4
    """M: whole episodes per update for L_rew (paper: 4); RRD samples from as many."""
    rrd_samples: int = 64
    """K: steps sampled from each of the M episodes per RRD update (Ren et al.: 64)."""

    # --- networks and optimisation (Table A1, A3) -------------------------------------------------
    hidden: int = 256
    """Width of the two hidden layers of every MLP (paper: 256)."""
    lr: float = 3e-4
    """Adam learning rate of phi_rew, phi_dyn, phi_cau, actor, critics, temperature (paper: 3e-4)."""
    causal_lr: float = 0.0
    """Adam learning rate of phi_cau's logits; 0 uses --lr. Adam moves a logit by about this much
    per update, so short runs (tests, the synthetic env) need a larger one to settle."""
    gamma: float = 0.99
    """SAC discount. The paper's 'discount 1.00' is the return's gamma; the authors' SAC uses 0.99."""
    tau: float = 0.005
    """Polyak step of the target critics: target <- (1 - tau) target + tau critic (authors: 0.005)."""
    init_alpha: float = 1.0
    """Initial SAC temperature; it is learned towards entropy -d_a."""
    n_gaussians: int = 3
    """Mixture components of the phi_dyn MDN (paper: 3)."""

    # --- the causal model ------------------------------------------------------------------------
    sparsity: tuple[float, float, float, float, float] | None = None
    """lambda_1..5 (s->r, a->r, s->s off-diag, s->s diag, a->s); default: Table A2 for the task, else
    relative weights (see --sparsity-scale)."""
    sparsity_form: SparsityForm = "ce"
    """'ce': each edge's cross-entropy against 'absent' (authors' code); 'l1': L1 on P(edge)."""
    sparsity_reduce: SparsityReduce = "auto"
    """L_sp per group of edges: 'sum' over its edges, or 'mean' (the authors' code, for which
    Table A2's lambdas were tuned: on HalfCheetah the sum is 6x (a->r) to 272x (s->s off-diag) it);
    'auto': 'mean' for a task of Table A2, 'sum' elsewhere (a relative lambda is per edge)."""
    sparsity_gate: bool | None = None
    """Count L_sp's reward terms only while L_rew <= --reward-gate and its dynamics terms only while
    L_dyn <= --dynamics-gate, each on the current batch (the authors' code); off: always. Unset: on
    for a task of Table A2, off elsewhere."""
    sparsity_scale: SparsityScale = "auto"
    """'target': lambda_1 and lambda_2 multiply the variance, over the buffer's finished episodes, of
    L_rew's target (R/T for --reward-loss-form mean, R for sum), so they are shares of that variance:
    the same weights at any return scale and episode length. 'none': absolute weights (Table A2's).
    'auto': 'none' for a task of Table A2, 'target' elsewhere."""
    reward_gate: float = 1e-4
    """L_rew threshold of --sparsity-gate (the authors' --reward-loss-sh)."""
    dynamics_gate: float = 0.5
    """L_dyn threshold of --sparsity-gate (the authors' --dyn-loss-sh)."""
    gumbel_tau: float = 1.0
    """Gumbel-Softmax temperature of the straight-through masks (authors: 0.01; see docs/design.md)."""
    reward_mask_sampling: MaskSampling = "step"
    """'step': a fresh Gumbel mask of s->r, a->r per step of the M trajectories (a T*M-sample
    gradient estimate); 'batch': one mask per update for all of them."""
    mask_init: float = 0.0
    """Initial logit gap (exists - absent) of every edge; 0 = P(edge) 0.5, greedy keeps it."""
    policy_horizon: int = 1
    """K of c^{s->pi}: state dims that reach the reward within K steps through C^{s->s} (paper: 1)."""
    compact_policy_state: bool = True
    """Feed actor and critics c^{s->pi} * s (Eq. 7). False feeds the whole state (ablation)."""
    reward_loss_form: RewardLossForm = "mean"
    """L_rew as (R/T - mean r~)^2 ('mean', the authors' code) or (R - sum r~)^2 ('sum', Eq. 4)."""

    # --- the evidence of the reward edges (grd_viz.learn.evidence) --------------------------------
    evidence: bool = True
    """At each evaluation, test every reward edge on the buffer's episodes (a doubly robust test of
    each input against all the others, cross-fitted by episode, groups for what the data cannot tell
    apart, placebos; an effect with its interval per edge; stored in the history)."""
    evidence_min_episodes: int = 20
    """Finished episodes the buffer needs before the evidence is taken."""
    evidence_splits: int = 10
    """Folds of episodes the evidence is cross-fitted over: every episode's residuals come from
    models fitted on the other folds (at most a third of the episodes)."""
    reward_edges: RewardEdges = "learned"
    """The s->r and a->r edges phi_rew and the compact policy state use: 'learned' (the greedy
    masks, Eq. A14) or 'evidence' (the edges the evidence confirms, from its first taking on)."""

    # --- output ---------------------------------------------------------------------------------
    out: str = ""
    """Run folder (checkpoint.pt, metrics.jsonl, the replay buffer); default runs/<env>-<method>-s<seed>
    in the working folder. A folder that holds a run is refused unless resumed or --overwrite."""
    save_buffer: bool = True
    """Save the replay buffer beside the checkpoint (buffer-<step>.npz) so --resume goes on with it."""
    progress: bool = True
    """Show a progress bar (steps/s, last eval return, losses)."""
    threads: int = 0
    """torch intra-op threads; 0: all cores when the run is alone, and a fair share while other runs
    train on the machine (rechecked every few seconds; see grd_viz.learn.cores)."""
    compile: bool = True
    """Run SAC's update and GRD's model step (their hand-written gradients) through torch.compile:
    the elementwise work fused into C++ loops around the same GEMMs, compiled at the first update
    (and cached on disk). If it fails (no C++ compiler) the run says so and goes on eagerly. The
    same arithmetic up to float rounding."""

    device: Device = "auto"
    """Where the networks, their updates and the sampled batches live: 'cpu', 'cuda' (refused where
    torch sees no GPU), or 'auto' (a GPU when torch sees one, else the CPU). A checkpoint is written
    with its tensors on the CPU, so it loads anywhere; the replay and the dashboard always read on
    the CPU. The bit-for-bit resume is the CPU's (on a GPU a resumed run tracks the uninterrupted one
    to float rounding)."""

    def __post_init__(self) -> None:
        if isinstance(self.sparsity, (list, tuple)):
            try:
                self.sparsity = tuple(float(x) for x in self.sparsity)  # type: ignore[assignment]
            except (TypeError, ValueError):
                raise GrdVizError(f"--sparsity takes five numbers (got {self.sparsity!r:.60})") from None
        self.validate()

    # ---------------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise GrdVizError with a one-line message for any out-of-range field."""
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise GrdVizError(msg)

        self._check_types()
        need(self.method in METHODS, f"--method {self.method!r} is unknown; choose one of {', '.join(METHODS)}")
        for name in ("steps", "eval_every", "checkpoint_every", "log_every", "buffer_size",
                     "batch_size", "num_trajectories", "rrd_samples", "hidden", "n_gaussians", "policy_horizon"):
            need(getattr(self, name) >= 1, f"{flag_of(name)} must be >= 1 (got {getattr(self, name)})")
        for name in ("warmup_steps", "eval_episodes", "max_episode_steps", "threads", "evidence_min_episodes"):
            need(getattr(self, name) >= 0, f"{flag_of(name)} must be >= 0 (got {getattr(self, name)})")
        for name in ("updates_per_step", "lr", "causal_lr", "gamma", "tau", "init_alpha", "gumbel_tau", "mask_init",
                     "reward_gate", "dynamics_gate"):
            need(math.isfinite(getattr(self, name)), f"{flag_of(name)} must be a finite number "
                                                     f"(got {getattr(self, name)})")
        for name, top in LIMITS.items():  # sizes that would take the machine down before any error
            need(getattr(self, name) <= top, f"{flag_of(name)} must be at most {top} (got {getattr(self, name)})")
        need(0 <= self.seed < 2 ** 32, f"--seed must be in 0..2**32-1 (got {self.seed})")
        need(self.updates_per_step >= 0, f"--updates-per-step must be >= 0 (got {self.updates_per_step})")
        need(self.lr > 0, f"--lr must be > 0 (got {self.lr})")
        need(self.causal_lr >= 0, f"--causal-lr must be >= 0 (got {self.causal_lr})")
        need(0 < self.gamma <= 1, f"--gamma must be in (0, 1] (got {self.gamma})")
        need(0 < self.tau <= 1, f"--tau must be in (0, 1] (got {self.tau})")
        need(self.gumbel_tau > 0, f"--gumbel-tau must be > 0 (got {self.gumbel_tau})")
        need(self.init_alpha > 0, f"--init-alpha must be > 0 (got {self.init_alpha})")
        hints = typing.get_type_hints(type(self))
        need(self.evidence_splits >= 1, f"--evidence-splits must be >= 1 (got {self.evidence_splits})")
        for name in ("sparsity_form", "sparsity_reduce", "sparsity_scale", "reward_mask_sampling", "reward_loss_form",
                     "reward_edges", "device"):
            allowed = typing.get_args(hints[name])
            need(getattr(self, name) in allowed, f"{flag_of(name)} must be one of "
                                                 f"{', '.join(map(repr, allowed))} (got {getattr(self, name)!r})")
        if self.sparsity is not None:
            need(len(self.sparsity) == 5 and all(math.isfinite(x) and x >= 0 for x in self.sparsity),
                 "--sparsity takes five non-negative numbers (s->r a->r s->s-offdiag s->s-diag a->s)")
        need(isinstance(self.env_kwargs, dict), "--env-kwargs must be a JSON object")
        check_env_kwargs(self.env_kwargs)

    def _check_types(self) -> None:
        """Each field holds its annotated type (a checkpoint's config is data from a file)."""
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            v, hint = getattr(self, f.name), hints[f.name]
            flag = flag_of(f.name)
            if hint is bool:
                ok = isinstance(v, bool)
            elif hint is int:
                ok = isinstance(v, int) and not isinstance(v, bool)
            elif hint is float:
                ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            elif hint is str or typing.get_origin(hint) is Literal:  # a Literal's values: validate()
                ok = isinstance(v, str)
            elif f.name == "env_kwargs":
                ok = isinstance(v, dict) and all(isinstance(k, str) for k in v)
            elif f.name == "sparsity":
                ok = v is None or (isinstance(v, tuple) and all(isinstance(x, float) for x in v))
            elif f.name == "sparsity_gate":
                ok = v is None or isinstance(v, bool)
            else:  # pragma: no cover - a new field of another type must say how it is checked
                raise TypeError(f"TrainConfig.{f.name}: no type check for {hint}")
            if not ok:
                kind = "str" if typing.get_origin(hint) is Literal else getattr(hint, "__name__", hint)
                raise GrdVizError(f"{flag} must be of type {kind}, "
                                  f"got {type(v).__name__} {v!r:.60}")
            if hint is float:
                setattr(self, f.name, float(v))

    @property
    def lambdas(self) -> tuple[float, float, float, float, float]:
        return self.sparsity if self.sparsity is not None else default_sparsity(self.env)

    @property
    def sparsity_plan(self) -> Sparsity:
        """L_sp with its 'auto' parts resolved: a task of Table A2 gets the authors' form (its
        lambdas, each group's mean, gated); any other task summed, ungated, relative weights."""
        a2 = in_table_a2(self.env)
        return Sparsity(self.lambdas, self.sparsity_form,
                        self.sparsity_reduce if self.sparsity_reduce != "auto" else ("mean" if a2 else "sum"),
                        self.sparsity_gate if self.sparsity_gate is not None else a2,
                        self.sparsity_scale == "target" or (self.sparsity_scale == "auto" and not a2))

    def run_dir(self) -> str:
        if self.out:
            return self.out
        name = task_name(self.env)
        return f"runs/{name}-{self.method}-s{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if d["sparsity"] is not None:
            d["sparsity"] = list(d["sparsity"])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Rebuild from a checkpoint's dict; unknown keys are refused, missing ones take defaults."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise GrdVizError(f"config has unknown fields {sorted(unknown)} (written by a newer grd-viz?)")
        return cls(**d)


def field_docs(cls: type = TrainConfig) -> dict[str, str]:
    """The docstring under each field of a dataclass, read from its source."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # source not available (frozen install)
        return {}
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant) \
                    and isinstance(nxt.value.value, str):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


@dataclass(frozen=True)
class Flag:
    """How one TrainConfig field is a ``grd-viz train`` flag: the one table the command line is
    built from (grd_viz.cli) and a config is written back as flags from (the sweep's trials)."""

    field: str
    flag: str      # --field-name
    kind: str      # "bool" (--x / --no-x), "json" (an object), "five" (five numbers), "choice", "value"
    type: Any      # the parsed type of a "value"
    choices: tuple[str, ...] = ()
    help: str = ""

    def render(self, value: Any) -> list[str]:
        """The flags that give the field ``value``."""
        import json

        if self.kind == "bool":
            return [self.flag if value else "--no-" + self.flag[2:]]
        if self.kind == "five":
            return [self.flag, *map(repr, value)]
        if self.kind == "json":
            return [self.flag, json.dumps(value)]
        return [self.flag, repr(value) if isinstance(value, float) else str(value)]


def flags() -> list[Flag]:
    """Every TrainConfig field as a flag, help from its docstring."""
    docs = field_docs()
    hints = typing.get_type_hints(TrainConfig)
    out = []
    for f in dataclasses.fields(TrainConfig):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        hint = hints[f.name]
        if hint is bool or f.name == "sparsity_gate":  # (sparsity_gate: unset is the task's default)
            kind = "bool"
        elif f.name == "env_kwargs":
            kind = "json"
        elif f.name == "sparsity":
            kind = "five"
        elif typing.get_origin(hint) is Literal:
            kind = "choice"
        else:
            kind = "value"
        out.append(Flag(f.name, flag_of(f.name), kind, hint,
                        typing.get_args(hint) if kind == "choice" else (),
                        f"{docs.get(f.name, '')} (default: {default})"))
    return out


def as_flags(cfg: TrainConfig, skip: tuple[str, ...] = ("out",)) -> list[str]:
    """``grd-viz train`` flags that rebuild ``cfg``: the fields that differ from the defaults."""
    base = TrainConfig()
    out: list[str] = []
    for fl in flags():
        value = getattr(cfg, fl.field)
        if fl.field not in skip and value != getattr(base, fl.field):
            out += fl.render(value)
    return out
