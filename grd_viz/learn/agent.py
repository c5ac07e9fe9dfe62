"""A GRD agent: a reward redistributor and a SAC learner, and the one update that joins them."""

from __future__ import annotations

import numpy as np
import torch

from grd_viz.config import TrainConfig
from grd_viz.envs.make import EnvSpec
from grd_viz.fast import sac_grads
from grd_viz.learn import devices
from grd_viz.learn.buffer import ReplayBuffer
from grd_viz.learn.redistribution import Redistributor, make_redistributor
from grd_viz.learn.sac import SAC


class Agent:
    """``device``: where its networks live and its updates run (:mod:`grd_viz.learn.devices`); they
    are built on the CPU and moved, so the first weights are the seed's on any device.
    ``compiled_acting``: a sampled action on the CPU is one compiled program while SAC's updates
    are compiled (:meth:`act`). The trainer's agent acts so, once a step beside the updates'
    programs; an agent that only acts (a loaded checkpoint's, collecting episodes) acts eagerly,
    and pays no compile for it."""

    def __init__(self, cfg: TrainConfig, spec: EnvSpec, device: torch.device = devices.CPU,
                 compiled_acting: bool = False):
        self.cfg, self.spec, self.device = cfg, spec, torch.device(device)
        self.compiled_acting = compiled_acting
        self.redistributor: Redistributor = make_redistributor(cfg.method, spec.obs_dim, spec.act_dim, cfg)
        self.sac = SAC(spec.obs_dim, spec.act_dim, spec.action_low, spec.action_high, cfg)
        if self.device.type != "cpu":
            self.redistributor.to(self.device)
            self.sac.to(self.device)
        self.refresh_policy_mask()

    # ------------------------------------------------------------------ acting
    def refresh_policy_mask(self) -> None:
        """c^{s->pi} from the current greedy masks (recomputed after every model update)."""
        self.policy_mask = self.redistributor.policy_mask()

    def use_evidence(self, evidence) -> None:
        """``--reward-edges evidence``: r~ and c^{s->pi} from the edges the evidence confirms."""
        self.redistributor.decide_reward_edges(evidence.decided("state"), evidence.decided("action"))
        self.refresh_policy_mask()

    def policy_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return obs if self.policy_mask is None else obs * self.policy_mask

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """The policy's action for one observation: sampled, or its mean squashed
        (``deterministic``). With ``compiled_acting``, while SAC's updates are compiled, on the
        CPU, a sampled action is one compiled program (``sac_grads.act``); :meth:`act_eager` is
        its reference."""
        if not deterministic and self.compiled_acting and self.sac.compiled and self.device.type == "cpu":
            return sac_grads.act(self.sac, obs, self.policy_mask)
        return self.act_eager(obs, deterministic)

    @torch.inference_mode()
    def act_eager(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        x = self.policy_obs(torch.as_tensor(obs, dtype=torch.float32, device=self.device)[None])
        a = self.sac.actor.deterministic(x) if deterministic else self.sac.actor.sample(x, with_logp=False)[0]
        return a[0].cpu().numpy()

    @property
    def has_reward_model(self) -> bool:
        return self.redistributor.has_reward_model

    @torch.no_grad()
    def predicted_reward(self, obs, act, next_obs) -> np.ndarray | None:
        """r~ of the method's per-step reward model, or None for a method without one."""
        t = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.device)  # noqa: E731
        r = self.redistributor.reward(t(obs), t(act), t(next_obs))
        return None if r is None else r.cpu().numpy()

    # ------------------------------------------------------------------ learning
    def update(self, buffer: ReplayBuffer, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """One iteration of Algorithm 1's inner loop: the SAC batch's compact state and r~ from the
        generative model as sampled (lines 149-151), its update (152-154), then SAC (155)."""
        cfg = self.cfg
        traj = buffer.sample_trajectories(cfg.num_trajectories, rng,
                                          cfg.reward_loss_form) if self.redistributor.uses_trajectories else None
        if self.redistributor.top_episodes:  # IRCR: half the batch from the best episodes
            trans = buffer.sample_ircr(cfg.batch_size, rng)
        else:
            trans = buffer.sample_transitions(cfg.batch_size, rng, self.redistributor.complete_transitions)
        if self.device.type != "cpu":  # the buffer samples in host memory
            trans = trans.to(self.device)
            traj = traj.to(self.device) if traj is not None else None
        metrics, mask, reward = self.redistributor.step(traj, trans)
        masked = (lambda x: x) if mask is None else (lambda x: x * mask)  # noqa: E731
        metrics.update(self.sac.update(masked(trans.obs), trans.act, reward, masked(trans.next_obs), trans.done))
        metrics["reward/pred_mean"] = metrics.pop("sac/reward")  # the mean r~ SAC learned from
        self.refresh_policy_mask()  # acting and checkpoints: c^{s->pi} of the model as it is now
        return metrics

    # ------------------------------------------------------------------ state
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**self.redistributor.optimizers(), **self.sac.optimizers()}

    def adams(self) -> dict:
        """Every optimizer by name as a :class:`~grd_viz.learn.adam.LazyAdam` (none built)."""
        return {**self.redistributor.adams, **self.sac.adams}

    def model_state(self) -> dict[str, dict]:
        """The weights, on the CPU (a checkpoint loads anywhere)."""
        return devices.to_cpu({"redistributor": self.redistributor.state_dict(), "sac": self.sac.state_dict()})

    def optimizer_state(self) -> dict[str, dict]:
        """The optimizers' states, on the CPU; loading puts them on the parameters' device."""
        return devices.to_cpu({k: o.state_dict() for k, o in self.optimizers().items()})

    def load_state(self, models: dict, optimizers: dict | None = None) -> None:
        self.redistributor.load_state_dict(models["redistributor"])
        self.sac.load_state_dict(models["sac"])
        if optimizers is not None:
            for k, o in self.optimizers().items():
                o.load_state_dict(optimizers[k])
        self.refresh_policy_mask()
