"""Issue 15 probe (session 18): can a 3x64 MLP on (s, g - s) learn the spiral's path distance (supervised)?

Usage: .venv/bin/python docs/results/probes/geo_fit.py [WIDTH]
"""
import sys, numpy as np, torch
from hacx_envs import layouts
torch.set_num_threads(1); torch.manual_seed(0); rng = np.random.default_rng(0)
lay = layouts.spiral_maze(); centres, along = layouts.corridor_cells(lay, cell=0.5)
width = int(sys.argv[1]) if len(sys.argv) > 1 else 64; maxd = float(sys.argv[2]) if len(sys.argv) > 2 else 1e9
N = len(centres); print("cells", N, "corridor", along.max())
def pairs(n):
    i = rng.integers(N, size=4 * n); j = rng.integers(N, size=4 * n)
    keep = np.abs(along[i] - along[j]) <= maxd
    i, j = i[keep][:n], j[keep][:n]
    x = np.concatenate([centres[i] / 25.0, (centres[j] - centres[i]) / 25.0], 1)
    return torch.tensor(x, dtype=torch.float32), torch.tensor(np.abs(along[i] - along[j]) / 20.0, dtype=torch.float32)
net = torch.nn.Sequential(torch.nn.Linear(4, width), torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU(), torch.nn.Linear(width, 1))
opt = torch.optim.Adam(net.parameters(), 1e-3)
X, Y = pairs(200000)
for step in range(20001):
    b = torch.randint(0, len(X), (256,))
    loss = ((net(X[b])[:, 0] - Y[b]) ** 2).mean(); opt.zero_grad(); loss.backward(); opt.step()
    if step % 5000 == 0:
        with torch.no_grad():
            # argmax test: from corridor states every 10 m, goal +60 m along; candidates = corridor cells within 22 m box
            progs = []
            for d in np.arange(0, along.max() - 60, 10.0):
                i0 = int(np.abs(along - d).argmin()); jg = int(np.abs(along - (d + 60)).argmin())
                ok = np.all(np.abs(centres - centres[i0]) <= 22.5, 1)
                c = centres[ok]; x = np.concatenate([c / 25.0, (centres[jg] - c) / 25.0], 1)
                pred = net(torch.tensor(x, dtype=torch.float32))[:, 0].numpy()
                progs.append(along[ok][pred.argmin()] - along[i0])
            progs = np.array(progs)
            print(f"w={width} maxd={maxd} step {step} mse {loss.item():.3f} argmin-subgoal progress median {np.median(progs):.1f} fwd {np.mean(progs>0):.2f} within 0-30 m {np.mean((progs>0)&(progs<=30)):.2f}", flush=True)
