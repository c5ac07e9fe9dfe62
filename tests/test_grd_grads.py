"""GRD's generative model step with hand-written gradients (grd_viz.fast.grd_grads, what
``GRD.update`` runs) against the autograd reference ``GRD.update_autograd``: the same masks from
the same seed, every parameter's gradient and every loss to float32 rounding, across the config's
forms; over many steps the parameters stay with the reference; the compiled form tracks eager."""

import copy

import pytest
import torch

from grd_viz.config import TrainConfig
from grd_viz.fast import compiling, grd_grads
from grd_viz.learn.buffer import TrajectoryBatch, TransitionBatch
from grd_viz.learn.redistribution import GRD

D_S, D_A = 5, 2


def _grd(seed=0, compile=False, **kw):
    torch.manual_seed(seed)
    cfg = TrainConfig(env="HalfCheetah-v5", hidden=32, compile=compile, **kw)
    g = GRD(D_S, D_A, cfg)
    with torch.no_grad():  # logits away from 0, so that masks differ between edges
        for p in g.causal.parameters():
            p.add_(torch.randn_like(p))
        # the MDN's log stds: one component above the clamp's range, one below, one inside
        g.dynamics.net[4].bias[2 * g.dynamics.k:] = torch.tensor([5.0, -8.0, 0.0])
    return g


def _batches(step, m=3, t=7, n=16):
    gen = torch.Generator().manual_seed(step)
    valid = torch.ones(m, t)
    valid[1, 5:] = 0  # a shorter episode, zero-padded
    traj = TrajectoryBatch(obs=torch.randn(m, t, D_S, generator=gen) * valid[..., None],
                           act=torch.rand(m, t, D_A, generator=gen) * valid[..., None],
                           next_obs=torch.randn(m, t, D_S, generator=gen), valid=valid,
                           returns=torch.randn(m, generator=gen) * 5, target_var=torch.tensor(2.5))
    z = torch.zeros(n)
    next_obs = torch.randn(n, D_S, generator=gen)
    trans = TransitionBatch(obs=torch.randn(n, D_S, generator=gen), act=torch.rand(n, D_A, generator=gen),
                            next_obs=next_obs, done=z, episode_return=z, delayed=z, dense=z)
    return traj, trans


def _grads(g):
    return {k: p.grad.clone() for k, p in g.named_parameters() if p.grad is not None}


def _close(a, b, what, rtol=2e-5):
    scale = b.abs().max().clamp(min=1e-8)
    assert ((a - b).abs().max() / scale) <= rtol, what


BIG_SPARSITY = (0.3, 0.2, 0.1, 0.05, 0.4)  # so that L_sp's share of the logits' gradient shows


@pytest.mark.parametrize("kw", [{}, {"reward_mask_sampling": "batch"}, {"reward_loss_form": "sum"},
                                {"sparsity_form": "l1", "gumbel_tau": 0.5}, {"sparsity": BIG_SPARSITY},
                                {"sparsity": BIG_SPARSITY, "sparsity_form": "l1"},
                                {"sparsity": BIG_SPARSITY, "sparsity_reduce": "mean"},  # the authors' L_sp, gates open
                                {"sparsity": BIG_SPARSITY, "sparsity_reduce": "mean", "sparsity_gate": True,
                                 "reward_gate": 1e9, "dynamics_gate": 1e9},
                                {"sparsity": BIG_SPARSITY, "sparsity_gate": True, "reward_gate": 0.0,
                                 "dynamics_gate": 1e9},  # the reward terms gated off
                                {"sparsity": BIG_SPARSITY, "sparsity_scale": "target"},  # relative weights
                                {"sparsity": BIG_SPARSITY, "sparsity_scale": "none"},
                                {"sparsity": BIG_SPARSITY, "sparsity_scale": "target", "sparsity_reduce": "mean",
                                 "sparsity_gate": True, "reward_gate": 1e9, "dynamics_gate": 1e9}])
def test_hand_written_gradients_are_autograds(kw):
    hand = _grd(**kw)
    ref = copy.deepcopy(hand)
    traj, trans = _batches(0)
    torch.manual_seed(11)
    m_hand = grd_grads.update(hand, traj, trans)
    torch.manual_seed(11)
    m_ref = ref.update_autograd(traj, trans)
    g_hand, g_ref = _grads(hand), _grads(ref)
    assert g_hand.keys() == g_ref.keys()
    assert {"causal.s2r", "causal.a2s", "reward_model.net.0.weight", "dynamics.net.4.bias"} <= set(g_ref)
    for k in g_ref:
        _close(g_hand[k], g_ref[k], k)
    assert m_hand.keys() == m_ref.keys()
    for k in m_ref:
        _close(m_hand[k], m_ref[k], k, rtol=1e-5)
    for (k, a), b in zip(hand.state_dict().items(), ref.state_dict().values()):
        _close(a, b, k, rtol=1e-5)


def test_hand_written_steps_track_the_reference_and_update_dispatches(monkeypatch):
    """Over many steps the hand-written form stays with autograd's. ``GRD.update`` runs it when
    compiled, as the trainer's step (``grd_grads.step``); eagerly (``--no-compile``, or after a
    failed compile) it runs the autograd form, the faster one without inductor."""
    hand = _grd(2)
    ref = copy.deepcopy(hand)
    for step in range(25):
        traj, trans = _batches(step)
        torch.manual_seed(step)
        grd_grads.update(hand, traj, trans)
        torch.manual_seed(step)
        ref.update_autograd(traj, trans)
    for (k, a), b in zip(hand.state_dict().items(), ref.state_dict().values()):
        _close(a, b, k, rtol=1e-3)
    calls = []
    monkeypatch.setattr(grd_grads, "step", lambda *a: calls.append(a) or ({}, None, None))
    hand.compiled = True
    hand.update(*_batches(0))
    hand.compiled = False
    hand.update(*_batches(0))
    hand.compiled = True
    monkeypatch.setattr(compiling, "HAND_GRADS", False)
    hand.update(*_batches(0))
    assert len(calls) == 1


def _compiled_beside_eager(seed=3, lengths=(7, 7, 9, 9)):
    """A compiled model and its eager copy, updated on the same batches and noise, one step for
    each padded trajectory length in ``lengths``: where it changes (a longer episode), the
    compiled one recompiles, with dynamic shapes. Returns (compiled, eager, each step's
    (compiled, eager) metrics)."""
    comp = _grd(seed, compile=True)
    eager = copy.deepcopy(comp)
    eager.compiled = False
    metrics = []
    for step, t in enumerate(lengths):
        traj, trans = _batches(step, t=t)
        torch.manual_seed(step)
        m_c = comp.update(traj, trans)
        torch.manual_seed(step)
        metrics.append((m_c, eager.update(traj, trans)))
    return comp, eager, metrics


def test_compiled_model_step_is_the_eager_one():
    """``GRD.update`` compiled (the trainer's program, ``grd_grads.step_whole``) tracks eager,
    as one graph. The steady test below holds the same program to eager across a change of
    trajectory length and its recompile with dynamic shapes."""
    from torch._dynamo.utils import counters

    counters.clear()
    comp, eager, metrics = _compiled_beside_eager(lengths=(7, 7, 7))
    m_c, m_e = metrics[-1]
    assert comp.compiled, "the compiled path fell back to eager"
    assert not counters["graph_break"], dict(counters["graph_break"])  # one graph, no Python in between
    for (k, a), b in zip(comp.state_dict().items(), eager.state_dict().values()):
        _close(a, b, k, rtol=1e-4)
    for k in m_e:
        _close(m_c[k], m_e[k], k, rtol=1e-4)


def test_step_takes_the_mask_and_reward_before_the_update_in_one_compiled_graph():
    """``GRD.step``: c^{s->pi} and r~ of the SAC batch from the model as sampled (Algorithm 1,
    lines 149-151), then the update; compiled, all of it (the Adam step included, on the
    optimizer's own states) is one graph, called once (one compiled region in the profile: the
    program may come from an earlier test's compile), and it tracks the eager step."""
    from torch._dynamo.utils import counters
    from torch.profiler import ProfilerActivity, profile

    counters.clear()
    comp = _grd(4, compile=True)
    eager = copy.deepcopy(comp)
    eager.compiled = False
    traj, trans = _batches(0)
    mask_before, reward_before = eager.policy_and_reward(trans)
    torch.manual_seed(0)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        m_c, mask_c, reward_c = comp.step(traj, trans)
    torch.manual_seed(0)
    m_e, mask_e, reward_e = eager.step(traj, trans)
    assert comp.compiled and not counters["graph_break"], dict(counters["graph_break"])
    regions = [e.name for e in prof.events() if e.name.startswith("Torch-Compiled Region")]
    assert len(regions) == 1, regions
    assert torch.equal(mask_c, mask_before) and torch.equal(mask_e, mask_before)
    assert torch.equal(reward_e, reward_before)
    assert torch.allclose(reward_c, reward_before, rtol=1e-5, atol=1e-6)
    for (k, a), b in zip(comp.state_dict().items(), eager.state_dict().values()):
        _close(a, b, k, rtol=1e-4)
    for k in m_e:
        _close(m_c[k], m_e[k], k, rtol=1e-4)
    assert not torch.allclose(comp.train_reward(trans), reward_before)  # the step came after
    for step in range(1, 4):
        torch.manual_seed(step)
        comp.step(*_batches(step))
        torch.manual_seed(step)
        eager.step(*_batches(step))
    for (k, a), b in zip(comp.state_dict().items(), eager.state_dict().values()):
        _close(a, b, k, rtol=1e-4)
    sa, sb = comp.opt.state_dict()["state"], eager.opt.state_dict()["state"]
    assert sa.keys() == sb.keys() and all(sa[i]["step"] == sb[i]["step"] == 4 for i in sa)
    for i in sa:
        for f in ("exp_avg", "exp_avg_sq"):
            _close(sa[i][f], sb[i][f], f"{i} {f}", rtol=1e-4)


def test_the_whole_step_run_eagerly_is_the_step_part_with_adam_step():
    whole, ref = _grd(6), _grd(6)
    for step in range(3):
        traj, trans = _batches(step)
        torch.manual_seed(step)
        with torch.no_grad():
            mask_w, reward_w, m_w = grd_grads.step_whole(*grd_grads._args(whole, traj, trans),
                                                         grd_grads.adam_slots(whole.opt))
        torch.manual_seed(step)
        with torch.no_grad():
            mask_r, reward_r, *out = grd_grads.step_part(*grd_grads._args(ref, traj, trans))
        m_r = grd_grads._apply(ref, out)
        _close(reward_w, reward_r, "reward", rtol=1e-4)
        for k in m_r:
            _close(m_w[k], m_r[k], k)
    for (k, a), b in zip(whole.state_dict().items(), ref.state_dict().values()):
        _close(a, b, k, rtol=1e-4)


def test_a_failed_compile_is_said_once_and_the_autograd_form_goes_on(capsys, monkeypatch):
    g = _grd(5, compile=True)

    def fail(*a, **k):
        raise RuntimeError("no C++ compiler")

    for part in (grd_grads.STEP_WHOLE, grd_grads.STEP_PART):
        monkeypatch.setattr(part, "compiled", lambda device="cpu": fail)
    ref = copy.deepcopy(g)
    ref.compiled = False
    for step in range(2):
        torch.manual_seed(step)
        m = g.update(*_batches(step))
        torch.manual_seed(step)
        m_ref = ref.update_autograd(*_batches(step))
    assert not g.compiled and m.keys() == m_ref.keys()
    for (k, a), b in zip(g.state_dict().items(), ref.state_dict().values()):
        _close(a, b, k, rtol=1e-4)
    err = capsys.readouterr().err
    assert err.count("torch.compile of GRD's model step failed (RuntimeError: no C++ compiler)") == 1


@pytest.mark.slow  # two compiles in an empty cache: its quick sibling is test_trainer's resume at another thread count
def test_a_kernel_compiled_at_one_thread_is_not_loaded_at_two(tmp_path, monkeypatch):
    """Inductor's C++ kernels compiled at one thread sum some reductions wrongly when a process at
    two threads loads them from the cache (the mixture's mean log-likelihood came out -0.03
    against 2.37). The cache key holds the thread count, so each thread count compiles its own;
    the model step, compiled at 1 thread and then at 2 in one process (dynamo recompiles on a
    change of thread count, and looks the kernels up in the cache), tracks eager at both."""
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path))
    was = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            comp, _, metrics = _compiled_beside_eager()
            assert comp.compiled  # it never turns back on once off
            for step, (m_c, m_e) in enumerate(metrics):
                for k in ("loss/rew", "loss/dyn"):
                    assert abs(float(m_c[k]) - float(m_e[k])) <= 1e-4 * abs(float(m_e[k])), (threads, step, k)
    finally:
        torch.set_num_threads(was)


def test_reward_is_the_networks_r_to_float32_rounding():
    """``GRD.reward`` (``grd_grads.reward``: the updates' products, oneDNN's at these sizes) gives
    ``GRD.score``'s r~ to float32 rounding: for a batch, a batch of batches and one step, and under
    decided edges."""
    torch.manual_seed(0)
    g = GRD(D_S, D_A, TrainConfig(env="HalfCheetah-v5", hidden=256))
    for shape in [(256,), (3, 5), ()]:
        obs, act = torch.randn(*shape, D_S), torch.randn(*shape, D_A)
        r = g.reward(obs, act, obs)
        assert r.shape == shape
        torch.testing.assert_close(r, g.score(obs, act, obs).detach(), rtol=1e-5, atol=1e-6)
    g.decide_reward_edges([1.0] * D_S, [0.0] * D_A)
    obs, act = torch.randn(256, D_S), torch.randn(256, D_A)
    torch.testing.assert_close(g.reward(obs, act, obs), g.score(obs, act, obs).detach(), rtol=1e-5, atol=1e-6)
    assert torch.equal(g.reward(obs, act, obs), g.reward(obs, act * 0 + 7, obs))  # no a->r edge in use


def test_column_sums_are_the_same_bits_at_one_and_two_threads():
    """The bias gradients' column sums (``grd_grads._column_sums``, a product) at the sizes of
    HalfCheetah's phi_rew (4000 rows) and phi_dyn (17 x 256 rows): the same bits at 1 and 2
    threads, as the resume guarantee needs, and the exact sums within float32 summation's error
    bound ((rows - 1) u sum |g|, u the unit roundoff)."""
    was = torch.get_num_threads()
    gen = torch.Generator().manual_seed(0)
    try:
        for rows in (4000, 17 * 256):
            g = torch.randn(rows, 256, generator=gen)
            sums = []
            for threads in (1, 2):
                torch.set_num_threads(threads)
                sums.append(grd_grads._column_sums(g))
            assert torch.equal(sums[0], sums[1]), rows
            assert sums[0].shape == (256,)
            exact, bound = g.double().sum(0), (rows - 1) * 2.0 ** -24 * g.double().abs().sum(0)
            assert ((sums[0].double() - exact).abs() <= bound).all(), rows
    finally:
        torch.set_num_threads(was)


def test_steady_model_steps_are_dynamos_bit_for_bit_and_a_new_trajectory_length_goes_through_it(monkeypatch):
    """The compiled model step runs steady like SAC's update (``compiling.STEADY``): after two
    steps through dynamo with the same layout, the code dynamo compiled is called directly (no
    cache lookup in the profile), and after its first such step, which probes AOT autograd's
    runtime wrapper, that code calls the program itself (``compiling.DIRECT``: no wrapper's
    event). A new padded trajectory length (an env that ends episodes early) sends the step
    through dynamo again, and every step, masks, r~, parameters and metrics, is that of a model
    whose every step goes through dynamo, bit for bit; and both track an eager copy's steps,
    the recompile with dynamic shapes included."""
    from torch.profiler import ProfilerActivity, profile

    s = _grd(11, compile=True)
    ref, eager = copy.deepcopy(s), copy.deepcopy(s)
    eager.compiled = False
    looked, wrapped = [], []
    with torch._dynamo.config.patch(recompile_limit=64):
        for step, t in enumerate((7, 7, 7, 7, 9, 9, 9)):
            batch = _batches(step, t=t)
            torch.manual_seed(step)
            monkeypatch.setattr(compiling, "STEADY", True)
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                m_s, mask_s, r_s = s.step(*batch)
            events = {e.key for e in prof.key_averages()}
            looked.append("TorchDynamo Cache Lookup" in events)
            wrapped.append(any("AOTDispatcher Runtime Wrapper" in e for e in events))
            torch.manual_seed(step)
            monkeypatch.setattr(compiling, "STEADY", False)
            m_r, mask_r, r_r = ref.step(*batch)
            assert torch.equal(mask_s, mask_r) and torch.equal(r_s, r_r), step
            assert m_s.keys() == m_r.keys() and all(torch.equal(m_s[k], m_r[k]) for k in m_s), step
            for (k, a), b in zip(s.state_dict().items(), ref.state_dict().values()):
                assert torch.equal(a, b), (step, k)
            torch.manual_seed(step)
            m_e, mask_e, r_e = eager.step(*batch)
            assert torch.equal(mask_s, mask_e), step
            _close(r_s, r_e, f"r~ {step}", rtol=1e-4)
            for k in m_e:
                _close(m_s[k], m_e[k], f"{k} {step}", rtol=1e-4)
    assert s.compiled and ref.compiled
    for (k, a), b in zip(s.state_dict().items(), eager.state_dict().values()):
        _close(a, b, k, rtol=1e-4)
    # the first step compiles (no lookup event where the function has no program yet)
    assert looked[1:] == [True, False, False, True, True, False], looked
    # the first steady step is the probe of AOT autograd's wrapper; the steps after it call the program themselves
    assert wrapped[1:] == [True, True, False, True, True, True], wrapped
