"""FlatAdam: bit-identical to torch.optim.Adam (parameters, moments, checkpoints both ways), and robust."""

from __future__ import annotations

import copy
import io

import pytest
import torch

from hacx_torchrl.flat_adam import FlatAdam


def net(out=5):
    # odd-sized parameters (biases of 5 and 1 elements: the kernels' scalar tails) beside vector-sized ones
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(7, 64), torch.nn.ReLU(), torch.nn.Linear(64, out), torch.nn.Tanh(),
                               torch.nn.Linear(out, 1))


def grads(params, gen):
    # magnitudes from 1e-8 to 10, so the moments and eps-dominated denominators are exercised
    return [torch.randn(p.shape, generator=gen) * 10.0 ** torch.randint(-8, 2, (1,), generator=gen).item()
            for p in params]


def run(opt, params, steps, gen):
    for _ in range(steps):
        for p, g in zip(params, grads(params, gen)):
            p.grad = g
        opt.step()


def assert_same(a, oa, b, ob):
    pa, pb = list(a.parameters()), list(b.parameters())
    assert all(torch.equal(x, y) for x, y in zip(pa, pb))
    for x, y in zip(pa, pb):
        for k in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(oa.state[x][k], ob.state[y][k]), k


def pair(lr=1e-2):
    a = net()
    b = copy.deepcopy(a)
    return a, torch.optim.Adam(a.parameters(), lr=lr), b, FlatAdam(b.parameters(), lr=lr)


def test_bit_identical_to_adam():
    a, oa, b, ob = pair()
    run(oa, list(a.parameters()), 300, torch.Generator().manual_seed(1))
    run(ob, list(b.parameters()), 300, torch.Generator().manual_seed(1))
    assert_same(a, oa, b, ob)
    assert not torch.equal(a[0].weight, net()[0].weight)  # it did move
    assert ob._flat is not None  # and it took the flat path


def test_backward_path_and_zero_grad():
    a, oa, b, ob = pair()
    x = torch.randn(32, 7)
    for _ in range(20):
        for m, o in ((a, oa), (b, ob)):
            o.zero_grad()
            (m(x) ** 2).mean().backward()
            o.step()
    assert_same(a, oa, b, ob)


@pytest.mark.parametrize("direction", ["adam_to_flat", "flat_to_adam"])
def test_checkpoints_go_either_way(direction):
    a, oa, b, ob = pair()
    src, src_opt = (a, oa) if direction == "adam_to_flat" else (b, ob)
    run(src_opt, list(src.parameters()), 50, torch.Generator().manual_seed(2))
    buf = io.BytesIO()
    torch.save({"net": src.state_dict(), "opt": src_opt.state_dict()}, buf)
    # resume into both kinds, then 50 more identical steps
    resumed = []
    for cls in (torch.optim.Adam, FlatAdam):
        buf.seek(0)
        ck = torch.load(buf)
        m = net()
        m.load_state_dict(ck["net"])
        o = cls(m.parameters(), lr=1e-2)
        o.load_state_dict(ck["opt"])
        run(o, list(m.parameters()), 50, torch.Generator().manual_seed(3))
        resumed.append((m, o))
    run(src_opt, list(src.parameters()), 50, torch.Generator().manual_seed(3))
    (m1, o1), (m2, o2) = resumed
    assert_same(m1, o1, m2, o2)
    assert_same(src, src_opt, m2, o2)


def test_replaced_parameter_tensors_are_followed():
    a, oa, b, ob = pair()
    gen_a, gen_b = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    run(oa, list(a.parameters()), 5, gen_a)
    run(ob, list(b.parameters()), 5, gen_b)
    for m in (a, b):  # what module.to(...) does: new tensors behind the same Parameters
        for p in m.parameters():
            p.data = p.data.clone()
    run(oa, list(a.parameters()), 5, gen_a)
    run(ob, list(b.parameters()), 5, gen_b)
    assert_same(a, oa, b, ob)


def test_missing_gradient_falls_back_to_adam():
    # a parameter without a gradient is skipped by Adam (its step count lags): so here, then flat again
    a, oa, b, ob = pair()
    x = torch.randn(16, 7)
    for i in range(12):
        for m, o in ((a, oa), (b, ob)):
            o.zero_grad(set_to_none=True)
            y = m[1](m[0](x)) if i % 4 == 1 else m(x)  # the last layer unused: no gradient for it
            (y ** 2).mean().backward()
            o.step()
    assert_same(a, oa, b, ob)
    assert int(ob.state[b[4].weight]["step"]) == 9  # 12 steps, 3 without a gradient there
