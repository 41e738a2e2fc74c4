import pytest
import torch
from tensordict import TensorDict

from hacx_torchrl.flat_adam import FlatAdam
from hacx_torchrl.learner_process import LearnerProcess


def _net_and_opt():
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 1)
    return net, FlatAdam(net.parameters(), lr=0.1)


def _step(net, opt, rows):
    loss = (net(rows.get("x")) - rows.get(("next", "y"))).pow(2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    return {"loss": float(loss.detach())}


def _rows(n, seed):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"x": torch.randn(n, 3, generator=g), "next": {"y": torch.randn(n, 1, generator=g)}}, [n])


def test_each_job_runs_once_wherever_and_both_sides_see_every_update():
    # Adam steps on one net, alternating between the process and this one: the same
    # parameters and optimizer state as the same steps made here in order.
    net, opt = _net_and_opt()
    ref_net, ref_opt = _net_and_opt()
    batches = [_rows(n, s) for s, n in enumerate([8, 8, 16, 4, 16, 16, 4, 8])]  # a larger batch restages
    with LearnerProcess(lambda name, rows, extra: _step(net, opt, rows), share=[net, opt]) as proc:
        for i, b in enumerate(batches):
            proc.begin(2)
            if i % 2 == 0:  # the process's: this one never claims it
                proc.submit(1, "net", b)
                there = proc.finish()
                assert set(there) == {1} and not proc.claim(1)
                assert there[1] == _step(ref_net, ref_opt, b)
            else:  # claimed here first: run here on the staged rows, skipped there
                assert proc.claim(1) and proc.claim(0)  # an unsubmitted job is always ours
                proc.submit(1, "net", b)
                _step(net, opt, proc.staged(1)[0])
                assert proc.finish() == {}
                _step(ref_net, ref_opt, b)
        for p, q in zip(net.parameters(), ref_net.parameters()):
            assert torch.equal(p, q)
        assert int(opt.state[net.weight]["step"]) == len(batches)
        for k in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(opt.state[net.weight][k], ref_opt.state[ref_net.weight][k])


def test_a_claimed_job_is_skipped_there():
    net, opt = _net_and_opt()
    calls = torch.zeros(1).share_memory_()

    def run(name, rows, extra):
        calls.add_(1)
        return {}

    with LearnerProcess(run, share=[net]) as proc:
        proc.begin(1)
        assert proc.claim(0)  # taken here before the process sees it
        proc.submit(0, "a", _rows(2, 0), _rows(3, 1))
        assert proc.finish() == {}
    assert float(calls) == 0


def test_extra_rows_are_staged_beside_the_rows():
    net, _ = _net_and_opt()
    with LearnerProcess(lambda name, rows, extra: {"n": rows.shape[0], "m": float(extra.get("x").sum())},
                        share=[net]) as proc:
        rows, extra = _rows(4, 0), _rows(6, 1)
        proc.begin(1)
        proc.submit(0, "a", rows, extra)
        assert proc.finish() == {0: {"n": 4, "m": float(extra.get("x").sum())}}


def test_errors_there_are_raised_here_and_a_replaced_state_is_invalid():
    net, opt = _net_and_opt()

    def run(name, rows, extra):
        raise KeyError("boom")

    proc = LearnerProcess(run, share=[net, opt])
    try:
        proc.begin(1)
        proc.submit(0, "a", _rows(2, 0))
        with pytest.raises(RuntimeError, match="job 0 failed in the learner process(.|\n)*KeyError: 'boom'"):
            proc.finish()
        assert proc.valid()
        opt.load_state_dict(opt.state_dict())  # new state tensors, not the shared ones
        assert not proc.valid()
    finally:
        proc.close()
    assert not proc.valid()


def test_a_dead_process_is_an_error_not_a_hang():
    net, _ = _net_and_opt()
    proc = LearnerProcess(lambda name, rows, extra: {}, share=[net])
    proc._proc.kill()
    proc._proc.join()
    proc.begin(1)
    with pytest.raises((RuntimeError, OSError)):
        proc.submit(0, "a", _rows(2, 0))
        proc.finish()
    proc.close()


def test_refuses_what_it_cannot_share():
    with pytest.raises(TypeError, match="share takes modules and FlatAdam"):
        LearnerProcess(lambda *a: {}, share=[torch.zeros(2)])
    net = torch.nn.Linear(2, 1)
    opt = FlatAdam(net.parameters(), lr=1e-3, amsgrad=True)
    with pytest.raises(ValueError, match="needs the flat path"):
        LearnerProcess(lambda *a: {}, share=[opt])
