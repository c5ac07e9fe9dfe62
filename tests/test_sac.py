"""SAC's update: the autograd form (one backward for J_pi + J_alpha, one fused Adam call for actor
and temperature) is the textbook sequence of three losses, three backwards and three Adam steps,
bit for bit; the hand-written gradients (grd_viz.fast.sac_grads, what ``update`` runs) are autograd's
to float32 rounding."""

import copy

import numpy as np
import pytest
import torch

from grd_viz.config import TrainConfig
from grd_viz.fast import compiling, sac_grads
from grd_viz.learn.sac import SAC
from grd_viz.model.losses import actor_loss, alpha_loss, critic_loss


def textbook_update(s: SAC, obs, act, reward, next_obs, done):
    """CleanRL's / Stable-Baselines3's order: critic step, then actor step on the updated critic,
    then the temperature, each with its own backward and ``optimizer.step()``."""
    alpha = s.log_alpha.detach().exp()
    with torch.no_grad():
        next_act, next_logp = s.actor.sample(next_obs)
        next_q = s.critic_target(next_obs, next_act)
    l_q, _ = critic_loss(s.critic(obs, act), reward, done, next_q, next_logp, alpha, s.gamma)
    s.opt_critic.zero_grad()
    l_q.backward()
    s.opt_critic.step()
    pi, logp = s.actor.sample(obs)
    l_pi, _ = actor_loss(s.critic(obs, pi), logp, alpha)
    s.opt_actor.zero_grad()
    l_pi.backward()
    s.opt_actor.step()
    l_a, _ = alpha_loss(s.log_alpha, logp, s.target_entropy)
    s.opt_alpha.zero_grad()
    l_a.backward()
    s.opt_alpha.step()
    with torch.no_grad():
        for t, p in zip(s.critic_target.parameters(), s.critic.parameters()):
            t.lerp_(p, s.tau)


def _sac(seed=0, hidden=32, compile=False, dims=(5, 2)):
    torch.manual_seed(seed)
    cfg = TrainConfig(env="HalfCheetah-v5", method="sac-dense", progress=False, hidden=hidden, compile=compile)
    d_s, d_a = dims
    low, high = -2 * np.ones(d_a), np.linspace(1.0, 3.0, d_a)  # bounds: a scale and a shift
    return SAC(d_s, d_a, low, high, cfg)


# HalfCheetah's sizes: where oneDNN's products serve the critics, they run member by member
CHEETAH = (17, 6)


def _batch(step, n=64, dims=(5, 2)):
    gen = torch.Generator().manual_seed(step)
    d_s, d_a = dims
    obs = torch.randn(n, d_s, generator=gen)
    obs[:, 3] = 0.0  # a dimension c^{s->pi} masks out
    return (obs, torch.rand(n, d_a, generator=gen) * 2 - 1, torch.randn(n, generator=gen),
            torch.randn(n, d_s, generator=gen), (torch.rand(n, generator=gen) < 0.1).float())


def test_sac_update_autograd_is_the_textbook_sequence_bit_for_bit():
    fast = _sac()
    ref = copy.deepcopy(fast)
    for step in range(4):
        batch = _batch(step)
        torch.manual_seed(100 + step)
        metrics = fast.update_autograd(*batch)
        torch.manual_seed(100 + step)
        textbook_update(ref, *batch)
    for (name, a), b in zip(fast.state_dict().items(), ref.state_dict().values()):
        assert torch.equal(a, b), name
    for k, o in fast.optimizers().items():
        sa, sb = o.state_dict()["state"], ref.optimizers()[k].state_dict()["state"]
        assert sa.keys() == sb.keys() and all(torch.equal(sa[i][f], sb[i][f]) for i in sa for f in sa[i])
    assert {"loss/critic", "loss/actor", "loss/alpha", "sac/alpha"} <= set(metrics)
    assert all(p.requires_grad for p in fast.critic.parameters())


def _grads(s: SAC):
    return {name: p.grad.clone() for name, p in s.named_parameters() if p.grad is not None}


def _assert_close(a: torch.Tensor, b: torch.Tensor, what: str, rtol=2e-5):
    scale = b.abs().max().clamp(min=1e-8)
    assert ((a - b).abs().max() / scale) <= rtol, what


def test_hand_written_gradients_are_autograds():
    """One update from the same state and noise: every parameter's gradient (the critics' from
    J_Q, the actor's from J_pi, log alpha's from J_alpha) and every metric agree."""
    for seed, hidden, dims in ((0, 32, (5, 2)), (1, 256, (5, 2)), (2, 256, CHEETAH)):
        hand = _sac(seed, hidden, dims=dims)
        ref = copy.deepcopy(hand)
        batch = _batch(seed, n=256 if hidden == 256 else 64, dims=dims)
        torch.manual_seed(7)
        m_hand = sac_grads.update(hand, *batch)
        torch.manual_seed(7)
        m_ref = ref.update_autograd(*batch)
        g_hand, g_ref = _grads(hand), _grads(ref)
        assert g_hand.keys() == g_ref.keys() and any(k.startswith("actor.") for k in g_ref) and "log_alpha" in g_ref
        assert any(k.startswith("critic.") for k in g_ref)
        for k in g_ref:
            _assert_close(g_hand[k], g_ref[k], k)
        assert m_hand.keys() == m_ref.keys()
        for k in m_ref:
            _assert_close(m_hand[k], m_ref[k], k, rtol=1e-5)


def test_update_runs_the_hand_written_gradients_and_tracks_the_reference(monkeypatch):
    """``SAC.update`` is sac_grads.update; over many updates it stays with the autograd form
    (Adam amplifies rounding only in the last digits)."""
    hand = _sac(3)
    ref = copy.deepcopy(hand)
    for step in range(30):
        batch = _batch(step)
        torch.manual_seed(step)
        hand.update(*batch)
        torch.manual_seed(step)
        ref.update_autograd(*batch)
    for (k, a), b in zip(hand.state_dict().items(), ref.state_dict().values()):
        _assert_close(a, b, k, rtol=1e-3)
    calls = []
    monkeypatch.setattr(sac_grads, "update", lambda *a: calls.append(a) or {})
    hand.update(*_batch(0))
    monkeypatch.setattr(compiling, "HAND_GRADS", False)
    hand.update(*_batch(0))
    assert len(calls) == 1


def _same_state(a: SAC, b: SAC) -> None:
    """Parameters, buffers and optimizer states (steps, moments) of ``a`` and ``b`` bit-equal."""
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), k
    for k, o in a.optimizers().items():
        sa, sb = o.state_dict()["state"], b.optimizers()[k].state_dict()["state"]
        assert sa.keys() == sb.keys()
        for i in sa:
            for f in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(sa[i][f], sb[i][f]), (k, i, f)


def test_compiled_update_is_the_eager_one(capsys, monkeypatch):
    """``compile=True`` (the trainer's default) runs the whole update (both parts, the three Adam
    steps and the Polyak step) as one compiled graph: parameters, optimizer states and metrics
    stay with the eager hand-written update (two parts, ``adam_step``) over several updates; a
    compile that fails is said once and the update runs eagerly."""
    from torch._dynamo.utils import counters

    # the twin critics stacked (one bmm a layer), then member by member (HalfCheetah's sizes,
    # where oneDNN's products serve them)
    for hidden, n, dims in ((64, 128, (5, 2)), (128, 256, CHEETAH)):
        counters.clear()
        comp = _sac(4, hidden=hidden, compile=True, dims=dims)
        eager = copy.deepcopy(comp)
        eager.compiled = False
        for step in range(5):
            batch = _batch(step, n=n, dims=dims)
            torch.manual_seed(step)
            m_c = comp.update(*batch)
            torch.manual_seed(step)
            m_e = eager.update(*batch)
        assert comp.compiled, "the compiled path fell back to eager"
        assert not counters["graph_break"], dict(counters["graph_break"])
        assert counters["stats"]["unique_graphs"] == 1  # one program: nothing between its ops
        for (k, a), b in zip(comp.state_dict().items(), eager.state_dict().values()):
            _assert_close(a, b, k, rtol=1e-4)
        for k, o in comp.optimizers().items():
            sa, sb = o.state_dict()["state"], eager.optimizers()[k].state_dict()["state"]
            assert sa.keys() == sb.keys()
            for i in sa:
                assert sa[i]["step"] == sb[i]["step"] == 5
                for f in ("exp_avg", "exp_avg_sq"):
                    _assert_close(sa[i][f], sb[i][f], f"{k} {i} {f}", rtol=1e-4)
        for k in m_e:
            _assert_close(m_c[k], m_e[k], k, rtol=1e-4)

    broken = _sac(5, compile=True)
    def fail(*a, **k):
        raise RuntimeError("no C++ compiler\nsecond line")
    monkeypatch.setattr(sac_grads.WHOLE_UPDATE, "cpp_wrapper", True)
    for p in (sac_grads.WHOLE_UPDATE, sac_grads.CRITIC_PART, sac_grads.ACTOR_PART):
        monkeypatch.setattr(p, "compiled", lambda device="cpu": fail)
    m = broken.update(*_batch(0))
    broken.update(*_batch(1))
    err = capsys.readouterr().err
    assert not broken.compiled and set(m) == set(m_e)
    assert err.count("torch.compile of SAC's update failed (RuntimeError: no C++ compiler)") == 1
    assert "C++ wrapper" not in err  # the Python wrapper's failure is the one said


def test_the_program_called_from_cpp_is_the_one_called_from_python(monkeypatch):
    """On the CPU the compiled update's kernels are called from inductor's C++ wrapper
    (``CompiledPart.cpp_wrapper``); with its Python wrapper instead they are the same kernels in
    the same order: parameters and optimizer states agree bit for bit over several updates."""
    part = sac_grads.WHOLE_UPDATE
    assert part.cpp_wrapper
    runs = {}
    for cpp in (True, False):
        monkeypatch.setattr(part, "cpp_wrapper", cpp)
        s = _sac(6, hidden=128, compile=True, dims=CHEETAH)
        for step in range(4):
            torch.manual_seed(step)
            s.update(*_batch(step, n=256, dims=CHEETAH))
        assert s.compiled, "the compiled path fell back to eager"
        runs[cpp] = s
    assert {("cpu", True), ("cpu", False)} <= set(part._compiled)  # both programs ran
    _same_state(runs[True], runs[False])


def test_a_failed_cpp_wrapper_falls_back_to_the_python_one(capsys, monkeypatch):
    """A C++ wrapper that fails to build is said once; the program runs compiled with the Python
    wrapper from then on, not eagerly."""
    part = sac_grads.WHOLE_UPDATE
    monkeypatch.setattr(part, "cpp_wrapper", True)
    real = part.compiled

    def compiled(device="cpu"):
        if part.cpp_wrapper:
            def fail(*a, **k):
                raise RuntimeError("C++ compile error\nsecond line")
            return fail
        return real(device)

    monkeypatch.setattr(part, "compiled", compiled)
    s = _sac(7, hidden=128, compile=True, dims=CHEETAH)
    ref = copy.deepcopy(s)
    for step in range(2):
        torch.manual_seed(step)
        s.update(*_batch(step, n=256, dims=CHEETAH))
    assert s.compiled and not part.cpp_wrapper
    err = capsys.readouterr().err
    assert err.count("C++ wrapper for SAC's update failed (RuntimeError: C++ compile error); calling its "
                     "compiled kernels from Python") == 1 and "eagerly" not in err
    for step in range(2):  # the Python wrapper's program, from the same state
        torch.manual_seed(step)
        ref.update(*_batch(step, n=256, dims=CHEETAH))
    for (k, a), b in zip(s.state_dict().items(), ref.state_dict().values()):
        assert torch.equal(a, b), k


def test_the_twin_critics_member_by_member_are_the_stacked_form():
    """Where oneDNN's products serve the critics they run member by member: the Q values, the
    parameter gradients and the input gradient are the stacked form's (one bmm a layer, the
    plain products) to float32 rounding."""
    from grd_viz.fast import gemm

    critic = _sac(3, hidden=256, dims=CHEETAH).critic
    gen = torch.Generator().manual_seed(3)
    x, g = torch.randn(256, 23, generator=gen), torch.randn(2, 256, generator=gen)
    with torch.no_grad():
        q, cache = sac_grads.twin_forward(critic, x)
        grads, g_in = sac_grads.twin_backward(critic, cache, g, input_from=17)
        old = gemm.ONEDNN
        try:
            gemm.ONEDNN = False
            q_s, cache_s = sac_grads.twin_forward(critic, x)
            grads_s, g_in_s = sac_grads.twin_backward(critic, cache_s, g, input_from=17)
        finally:
            gemm.ONEDNN = old
    assert isinstance(cache[1], list) == gemm.ONEDNN and not isinstance(cache_s[1], list)
    old = sac_grads.MEMBERS
    try:  # the switch the benches time the two forms with
        sac_grads.MEMBERS = False
        with torch.no_grad():
            q_o, cache_o = sac_grads.twin_forward(critic, x)
    finally:
        sac_grads.MEMBERS = old
    assert not isinstance(cache_o[1], list)
    _assert_close(q_o, q, "Q, stacked on oneDNN's products")
    _assert_close(q, q_s, "Q")
    _assert_close(g_in, g_in_s, "input gradient")
    for (name, p), a, b in zip(critic.named_parameters(), grads, grads_s):
        assert a.shape == b.shape == p.shape
        _assert_close(a, b, name)


def test_the_whole_update_run_eagerly_is_the_two_parts_with_adam_step():
    """The function the compiler takes (Adam written out on the optimizers' states) is, run
    eagerly, the reference's update to float32 rounding, and a loaded optimizer state is the one
    it writes to."""
    whole = _sac(6)
    ref = copy.deepcopy(whole)
    for step in range(8):
        batch = _batch(step)
        if step == 4:  # a resume: the optimizers' states are replaced by loaded ones
            for o in whole.optimizers().values():
                o.load_state_dict(copy.deepcopy(o.state_dict()))
        torch.manual_seed(step)
        with torch.no_grad():
            m_w = sac_grads.whole_update(whole, *batch, sac_grads.adam_slots(whole.opt_critic),
                                         sac_grads.adam_slots(whole.opt_actor, whole.opt_alpha))
        torch.manual_seed(step)
        m_r = ref.update(*batch)
    for (k, a), b in zip(whole.state_dict().items(), ref.state_dict().values()):
        _assert_close(a, b, k, rtol=1e-4)
    for k in m_r:
        _assert_close(m_w[k], m_r[k], k, rtol=1e-4)
    for k, o in whole.optimizers().items():
        assert all(st["step"] == 8 for st in o.state.values()), k


# ---------------------------------------------------------------- steady calls ---------------
LOOKUP = "TorchDynamo Cache Lookup"  # the profiler's event of dynamo's entry: its guard check
WRAPPER = "AOTDispatcher Runtime Wrapper"  # the profiler's events of AOT autograd's runtime wrapper


def _events(fn) -> set[str]:
    """The names of the profiler's events while ``fn`` runs."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return {e.key for e in prof.key_averages()}


def test_steady_updates_skip_dynamos_entry_and_are_its_updates_bit_for_bit(monkeypatch):
    """After two calls through dynamo, the compiled update of the same agent on batches of the
    same layout runs steady (``compiling.STEADY``): the code dynamo compiled for it is called
    directly, with no cache lookup or guard check in the profile, and from the steady call after
    its probe on, that code calls the compiled program itself, without AOT autograd's runtime
    wrapper (``compiling.DIRECT``). Parameters, optimizer states and metrics are those of the same
    updates each through dynamo, bit for bit, across a resume (optimizer states replaced by loaded
    ones) too."""
    runs = {}
    for steady in (True, False):
        monkeypatch.setattr(compiling, "STEADY", steady)
        s = _sac(8, hidden=128, compile=True, dims=CHEETAH)
        metrics = []
        for step in range(6):
            if step == 3:  # a resume
                for o in s.optimizers().values():
                    o.load_state_dict(copy.deepcopy(o.state_dict()))
            torch.manual_seed(step)
            metrics.append(s.update(*_batch(step, n=256, dims=CHEETAH)))
        torch.manual_seed(6)
        events = _events(lambda s=s: s.update(*_batch(6, n=256, dims=CHEETAH)))
        assert s.compiled, "the compiled path fell back to eager"
        runs[steady] = (s, metrics, events)
    (steady, m_s, ev_s), (through, m_d, ev_d) = runs[True], runs[False]
    assert LOOKUP not in ev_s and LOOKUP in ev_d
    assert not any(WRAPPER in e for e in ev_s) and any(WRAPPER in e for e in ev_d)
    assert any("CompiledFxGraph" in e for e in ev_s), "the compiled program did not run"
    _same_state(steady, through)
    for a, b in zip(m_s, m_d):
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


class _Owner:
    """A compiled part's owner: its ``compiled`` flag, weakly referable."""

    compiled = True


def _doubled(owner, x):
    return x * 2, x.sum()


def _doubled_and_a_view(owner, x):
    return x * 2, x.t()  # a view of an input: AOT autograd's wrapper makes it again from the input


def test_a_steady_call_calls_the_program_itself_only_where_aot_autograds_wrapper_passes_all_through():
    """The first steady call probes AOT autograd's runtime wrapper around the program: where it
    hands the program the code's tensors and returns the program's outputs as they are, the calls
    after the probe call the program from dynamo's code themselves (no wrapper's event in their
    profile); where it does more (an output that is a view of an input, which the wrapper makes
    again from the input rather than take the program's), they keep the wrapper. Either way each
    call returns what the function returns."""
    x = torch.randn(2, 3, generator=torch.Generator().manual_seed(0))
    for fn, direct in ((_doubled, True), (_doubled_and_a_view, False)):
        part, owner = compiling.CompiledPart(fn, fn.__name__), _Owner()
        for _ in range(3):  # through dynamo twice, then the probe
            out = part(owner, x)
        events = _events(lambda part=part, owner=owner: part(owner, x))
        assert owner.compiled, "the compiled path fell back to eager"
        assert bool(part._steady[owner].direct) is direct and LOOKUP not in events
        assert any(WRAPPER in e for e in events) is not direct, events
        out = part(owner, x)
        assert torch.equal(out[0], x * 2)
        if fn is _doubled_and_a_view:
            assert out[1]._base is x and torch.equal(out[1], x.t())
        else:
            assert torch.equal(out[1], x.sum())


def test_a_steady_update_runs_no_op_outside_its_program():
    """A steady compiled update is one program: no torch op runs outside it (the actor's noise is
    drawn in it, the Adam steps' scalars are written through numpy), so the profile's top-level
    events are the program's call and dynamo's and AOT autograd's bookkeeping around it."""
    from torch.profiler import ProfilerActivity, profile

    s = _sac(8, hidden=128, compile=True, dims=CHEETAH)
    for step in range(3):
        s.update(*_batch(step, n=256, dims=CHEETAH))
    batch = _batch(3, n=256, dims=CHEETAH)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        s.update(*batch)
    assert s.compiled, "the compiled path fell back to eager"
    events = prof.events()
    top = [e.name for e in events if e.cpu_parent is None]
    program = [e for e in events if e.cpu_parent is None and "CompiledFxGraph" in e.name]
    assert len(program) == 1, top
    assert not [n for n in top if "::" in n], top  # aten::, grd_viz:: or mkldnn:: ops outside the program
    inside = {e.name for e in events if e.cpu_parent is not None}
    assert "aten::normal_" in inside, "the noise was not drawn in the program"


@pytest.mark.slow  # five compiles: its quick siblings are the steady tests here and in test_grd_grads
def test_a_steady_update_goes_through_dynamo_again_when_its_program_would_change(monkeypatch):
    """A steady call needs the agent, the batch's layout, the settings the program was traced
    with and torch's state of the call through dynamo before it. A new batch size, a changed
    hyperparameter of the agent (tau), a switch of grd_viz.fast (``gemm.LOOPS``), the thread
    count and ``compiling.forget()`` each send the next two updates through dynamo (a cache
    lookup in their profiles: a key is taken up when it repeats), the one after runs steady
    again, and every update is that of an agent whose every update goes through dynamo, bit for
    bit."""
    from grd_viz.fast import gemm

    s = _sac(9, hidden=32, compile=True)
    ref = copy.deepcopy(s)
    step = [0]

    def both(n=64) -> bool:
        """One update of each agent on the same batch: whether the steady one went through dynamo."""
        batch = _batch(step[0], n=n)
        torch.manual_seed(step[0])
        monkeypatch.setattr(compiling, "STEADY", True)
        looked_up = LOOKUP in _events(lambda: s.update(*batch))
        torch.manual_seed(step[0])
        monkeypatch.setattr(compiling, "STEADY", False)
        ref.update(*batch)
        step[0] += 1
        _same_state(s, ref)
        return looked_up

    threads = torch.get_num_threads()
    with torch._dynamo.config.patch(recompile_limit=64):
        try:
            both()  # compiles (no lookup event where the function has no program yet)
            assert both() and not both()  # through dynamo twice, then steady
            assert both(n=32) and both(n=32) and not both(n=32)
            s.tau = ref.tau = 0.01
            assert both(n=32) and both(n=32) and not both(n=32)
            monkeypatch.setattr(gemm, "LOOPS", not gemm.LOOPS)
            assert both(n=32) and both(n=32) and not both(n=32)
            torch.set_num_threads(threads + 1)
            assert both(n=32) and both(n=32) and not both(n=32)
            compiling.forget()
            assert both(n=32) and both(n=32) and not both(n=32)
        finally:
            torch.set_num_threads(threads)
    assert s.compiled and ref.compiled


def test_the_steady_key_holds_every_setting_the_update_is_compiled_for():
    """Each value that dynamo's guards hold SAC's compiled update to, of the agent itself or of a
    module of grd_viz, is in ``compiling.steady_key``: a setting that the program comes to read
    without the key holding it fails here, rather than letting a steady call run a stale
    program. (Reads dynamo's guards through its private API.)"""
    import re

    from torch._dynamo.eval_frame import _debug_get_cache_entry_list

    s = _sac(10, hidden=64, compile=True)  # the first program of test_compiled_update_is_the_eager_one
    s.update(*_batch(0, n=128))
    assert s.compiled
    entry = _debug_get_cache_entry_list(sac_grads.whole_update.__code__)[0]
    entry.guard_manager.populate_code_parts_for_debugging()
    compiling._switches()
    switches = {(space["__name__"], k) for space, k in compiling._SWITCHES}
    owner = {k for k, v in vars(s).items() if type(v) in (bool, int, float, str)}
    held = {"globals": set(), "owner": set()}
    for part in entry.guard_manager.code_parts:
        g = re.match(r"G\['(\w+)'\](?:\.(\w+))? == ", part)
        if g and (g[2] or g[1]).isupper():
            module = g[1][len("__import_"):].replace("_dot_", ".") if g[2] else sac_grads.__name__
            if module.startswith("grd_viz"):
                assert (module, g[2] or g[1]) in switches, part
                held["globals"].add(g[2] or g[1])
        o = re.match(r"L\['sac'\]\.(\w+) == ", part)
        if o:
            assert o[1] in owner, part
            held["owner"].add(o[1])
        # a submodule's own setting (the key holds the agent's alone)
        assert not re.match(r"L\['sac'\]\._modules\S* == ", part), part
    assert {"LOOPS", "SHORT", "ONEDNN", "MEMBERS"} <= held["globals"], held  # the test reads the guards
    assert {"tau", "gamma", "target_entropy"} <= held["owner"], held
