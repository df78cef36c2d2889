#!/usr/bin/env python3
"""Logged data of a plant that koopcert is not given: a mass on a hardening spring with
quadratic air drag and linear damping, pushed by a force u (standard library only).

    x'' = (-k x - k3 x^3 - c v - cd |v| v + u) / m

Each trajectory starts uniformly in X = [-1, 1]^2 and is driven by an input drawn uniformly
from [-2, 2] at every sample, held for T = 5 ms (zero-order hold; RK4 with 10 substeps).
Writes the koopcert data CSV (header traj,x1,x2,u1; the last row's input is unused)."""
import random
import sys

M, K, K3, C, CD = 1.0, 1.0, 2.0, 0.1, 0.5
T, SUB = 0.005, 10
TRAJ, STEPS = 200, 100


def rhs(x, v, u):
    return v, (-K * x - K3 * x**3 - C * v - CD * abs(v) * v + u) / M


def step(x, v, u):
    h = T / SUB
    for _ in range(SUB):
        k1 = rhs(x, v, u)
        k2 = rhs(x + h / 2 * k1[0], v + h / 2 * k1[1], u)
        k3 = rhs(x + h / 2 * k2[0], v + h / 2 * k2[1], u)
        k4 = rhs(x + h * k3[0], v + h * k3[1], u)
        x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return x, v


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "spring_drag.csv"
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    rng = random.Random(seed)
    rows = ["traj,x1,x2,u1"]
    for t in range(TRAJ):
        x, v = rng.uniform(-1, 1), rng.uniform(-1, 1)
        for k in range(STEPS + 1):
            u = rng.uniform(-2, 2) if k < STEPS else 0.0
            rows.append(f"{t},{x!r},{v!r},{u!r}")
            x, v = step(x, v, u)
    with open(out + ".tmp", "w") as fh:
        fh.write("\n".join(rows) + "\n")
    import os

    os.replace(out + ".tmp", out)


if __name__ == "__main__":
    main()
