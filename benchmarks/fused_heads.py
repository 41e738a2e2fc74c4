"""Lever prototype (issue 12): the levels' 3x64 networks as one batched network.

Forward + backward of 5 separate 3x64 MLPs (``F.linear``) against the same 5 stacked
into ``baddbmm`` calls, CPU time per call (``time.process_time``), 5 rounds of 200.

    python benchmarks/fused_heads.py 256    # the slow point's batch
    python benchmarks/fused_heads.py 1024   # the ant's
"""
import sys
import time

import torch

torch.set_num_threads(1)
L, n, d, h = 5, int(sys.argv[1]), 12, 64
Ws = [[torch.randn(h, d, requires_grad=True)] + [torch.randn(h, h, requires_grad=True) for _ in range(2)] + [torch.randn(1, h, requires_grad=True)] for _ in range(L)]
bs = [[torch.zeros(h, requires_grad=True) for _ in range(3)] + [torch.zeros(1, requires_grad=True)] for _ in range(L)]
xs = [torch.randn(n, d) for _ in range(L)]
SW = [torch.stack([Ws[l][k].detach() for l in range(L)]).transpose(1, 2).contiguous().requires_grad_() for k in range(4)]
SB = [torch.stack([bs[l][k].detach() for l in range(L)]).unsqueeze(1).requires_grad_() for k in range(4)]
X = torch.stack(xs)
def sep():
    for l in range(L):
        x = xs[l]
        for k in range(4):
            x = torch.nn.functional.linear(x, Ws[l][k], bs[l][k])
            if k < 3: x = torch.relu(x)
        g = torch.autograd.grad(x.mean(), Ws[l] + bs[l])
def fused():
    x = X
    for k in range(4):
        x = torch.baddbmm(SB[k], x, SW[k])
        if k < 3: x = torch.relu(x)
    g = torch.autograd.grad(x.mean(0).sum(), SW + SB)
for f in (sep, fused): f()
for r in range(5):
    out = []
    for f in (sep, fused):
        t = time.process_time()
        for _ in range(200): f()
        out.append((time.process_time() - t) / 200 * 1e3)
    print(f"batch {n}: separate {out[0]:.3f} ms, fused {out[1]:.3f} ms, ratio {out[0]/out[1]:.2f}")
