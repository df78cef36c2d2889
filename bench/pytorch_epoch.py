#!/usr/bin/env python3
"""A PyTorch float64 copy of one koopcert learner epoch, for s/epoch comparisons.

Mirrors frontend/src/learn (docs/performance.md): the same networks (encoder
n -> hidden -> N with tanh hidden layers and a linear output, or a tanh output
when alpha4 > 0; decoder N -> [16, 16] -> n; quadratic CLF
V = gamma |z|^2 + |(W(z) - W(0)) z|^2 + |M z|^2 with a tanh W-network of
clf_rows * N outputs), the same loss terms (L_recons, L_dyn of the
input-affine model with K_d, B, c from the epoch's EDMD held constant,
L_lyap with a = dV.(A z), b = dV.(Q z + q) and |b| smoothed by 1e-12, L_ROA,
L_level = variance of ln V over 256 boundary points), the same batch size
(256 pairs and 256 Lyapunov points per Adam step, z detached in the CLF
terms), one EDMD refit per epoch (encode all pairs, singular values of Psi,
Cholesky solve of the ridge normal equations) and the per-epoch violation
check over the whole Lyapunov set (6000 points).

The data are random states of the scaled box with the built-ins' counts
(timing does not depend on the values), and the Riccati matrix M is a fixed
random matrix (its solve is a few microseconds per epoch in koopcert).
dV is taken by torch.autograd.grad(create_graph=True), the usual PyTorch way.

Usage: python3 bench/pytorch_epoch.py [--threads 1] [--epochs 5] [--only NAME]
"""

import argparse
import math
import time

import torch

torch.set_default_dtype(torch.float64)

# the sizes `koopcert train --bench-suite` runs (its `--bench` output lists them)
CONFIGS = {
    "pendulum": dict(n=2, m=1, N=6, enc=[6], dec=[16, 16], clf=[6], rows=2, pairs=16000,
                     alpha=(1.0, 2.0, 0.01, 0.0), relative=False),
    "vanderpol": dict(n=2, m=1, N=4, enc=[6], dec=[16, 16], clf=[6], rows=2, pairs=16000,
                      alpha=(1.0, 2.0, 0.1, 0.001), relative=True),
    "cartpole": dict(n=4, m=1, N=6, enc=[16], dec=[16, 16], clf=[16], rows=2, pairs=32000,
                     alpha=(1.0, 3.0, 0.1, 0.0), relative=False),
    "cartpole_paper_sizes": dict(n=4, m=1, N=8, enc=[32, 32], dec=[16, 16], clf=[32, 32], rows=2,
                                 pairs=32000, alpha=(1.0, 3.0, 0.1, 0.0), relative=False),
}
BATCH = 256
LYAP_POINTS = 6000
LEVEL_POINTS = 256
ALPHA_LEVEL = 0.01
ETA, GAMMA4, GAMMA, U_BAR, RIDGE, T, LR = 0.01, 0.1, 0.1, 10.0, 1e-6, 0.05, 1e-3
SMOOTH = 1e-12


def mlp(sizes, out_tanh):
    layers = []
    for k in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[k], sizes[k + 1]))
        if k + 2 < len(sizes) or out_tanh:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


class Model(torch.nn.Module):
    def __init__(self, c):
        super().__init__()
        n, N = c["n"], c["N"]
        self.n, self.N, self.rows = n, N, c["rows"]
        self.enc = mlp([n] + c["enc"] + [N], out_tanh=c["alpha"][3] > 0)
        self.dec = mlp([N] + c["dec"] + [n], out_tanh=False)
        self.w = mlp([N] + c["clf"] + [c["rows"] * N], out_tanh=True)
        self.register_buffer("m", 0.1 * torch.randn(N, N))

    def encode(self, x):
        return self.enc(x) - self.enc(torch.zeros(1, self.n))

    def v(self, z):
        w = (self.w(z) - self.w(torch.zeros(1, self.N))).view(-1, self.rows, self.N)
        wz = (w * z[:, None, :]).sum(-1)
        return GAMMA * (z * z).sum(1) + (wz * wz).sum(1) + ((z @ self.m.T) ** 2).sum(1)


def edmd(model, x, u, xn, w):
    with torch.no_grad():
        z, zn = model.encode(x), model.encode(xn)
        k = z.shape[0]
        s = (w.sqrt() / math.sqrt(k))[:, None]
        psi_t = torch.cat([z, u[:, :1] * z, u], 1) * s  # input-affine: [z, u z, u]
        beta_t = zn * s
        sv = torch.linalg.svdvals(psi_t)
        cond = sv.max() / sv.min()
        gram = psi_t.T @ psi_t + RIDGE * torch.eye(psi_t.shape[1])
        chol = torch.linalg.cholesky(gram)
        mt = torch.cholesky_solve(psi_t.T @ beta_t, chol)
        resid = ((beta_t - psi_t @ mt) ** 2).sum()
        N = z.shape[1]
        m = mt.T
        return m[:, :N], m[:, N:2 * N], m[:, 2 * N], cond, resid


def clf_terms(model, z, a_m, q_m, q0, create_graph):
    z = z.detach().requires_grad_(True)
    v = model.v(z)
    (g,) = torch.autograd.grad(v.sum(), z, create_graph=create_graph)
    a = (g * (z @ a_m.T)).sum(1)
    b = (g * (z @ q_m.T + q0)).sum(1)
    return z, v, a, b


def epoch(model, opt, data, c):
    x, u, xn, w, lyap, level = data
    kd, b1, c1, _, _ = edmd(model, x, u, xn, w)
    a_m, q_m, q0 = (kd - torch.eye(c["N"])) / T, b1 / T, c1 / T
    al = c["alpha"]
    perm = torch.randperm(x.shape[0])
    lperm = torch.randperm(lyap.shape[0])
    steps = math.ceil(x.shape[0] / BATCH)
    for s in range(steps):
        idx = perm[s * BATCH:(s + 1) * BATCH]
        li = lperm[(s * BATCH) % lyap.shape[0]:][:BATCH]
        xb, ub, xnb, wb = x[idx], u[idx], xn[idx], w[idx]
        z, zn = model.encode(xb), model.encode(xnb)
        recons = ((model.dec(z) - xb) ** 2).sum(1).mean()
        pred = z @ kd.T + (z @ b1.T + c1) * ub
        dyn = (wb * ((zn - pred) ** 2).sum(1)).mean()
        with torch.no_grad():
            zl = model.encode(lyap[li])
        zl, v, a, b = clf_terms(model, zl, a_m, q_m, q0, True)
        zz = (zl * zl).sum(1)
        lyap_l = torch.relu(a - U_BAR * torch.sqrt(b * b + SMOOTH) + ETA * zz).mean()
        roa = (torch.sqrt(zz + SMOOTH) - GAMMA4 * v).mean()
        with torch.no_grad():
            zb = model.encode(level)
        lv = torch.log(model.v(zb))
        level_l = ((lv - lv.mean()) ** 2).mean()
        total = (al[0] * recons + al[1] * dyn + al[2] * lyap_l + al[3] * roa
                 + ALPHA_LEVEL * level_l)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
    # the per-epoch violation check over the whole Lyapunov set
    with torch.no_grad():
        zl = model.encode(lyap)
    zl, v, a, b = clf_terms(model, zl, a_m, q_m, q0, False)
    with torch.no_grad():
        bad = ((a - U_BAR * b.abs() + ETA * (zl * zl).sum(1) >= 0) | (v <= 0)).sum().item()
    return total.item(), bad


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)
    print(f"PyTorch {torch.__version__}, float64, {torch.get_num_threads()} threads, "
          f"{args.epochs} timed epochs after one warm-up")
    print(f"{'system':<24} {'pairs':>6} {'median s':>9} {'min s':>9}")
    for name, c in CONFIGS.items():
        if args.only and name != args.only:
            continue
        model = Model(c)
        opt = torch.optim.Adam(model.parameters(), lr=LR, betas=(0.9, 0.999), eps=1e-8)
        k = c["pairs"]
        x = 2 * torch.rand(k, c["n"]) - 1
        xn = x + 0.01 * torch.randn(k, c["n"])
        u = 2 * torch.rand(k, c["m"]) - 1
        w = torch.rand(k) + 0.5 if c["relative"] else torch.ones(k)
        lyap = 2 * torch.rand(LYAP_POINTS, c["n"]) - 1
        level = torch.sign(2 * torch.rand(LEVEL_POINTS, c["n"]) - 1)
        level[:, 1:] = 2 * torch.rand(LEVEL_POINTS, c["n"] - 1) - 1
        data = (x, u, xn, w, lyap, level)
        epoch(model, opt, data, c)  # warm-up
        times = []
        for _ in range(args.epochs):
            t0 = time.perf_counter()
            epoch(model, opt, data, c)
            times.append(time.perf_counter() - t0)
        times.sort()
        print(f"{name:<24} {k:>6} {times[len(times) // 2]:>9.4f} {times[0]:>9.4f}")


if __name__ == "__main__":
    main()
