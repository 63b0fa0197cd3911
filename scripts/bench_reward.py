#!/usr/bin/env python3
"""The peer of `auc bench reward`: B-Pref's reward ensemble in PyTorch (its `reward_model.py`:
3 members of Linear-LeakyReLU x3 (256 wide) - Linear - Tanh, one Adam at 3e-4 over every
member, per-member permutations, minibatches of 128, the members' cross-entropies summed, one
step per minibatch), CPU, one thread, on random labelled pairs of the same sizes: an epoch of
PEBBLE's reward learning, an iteration of SURF's (128 labelled and 4 x 128 unlabelled pairs per
member, temporally cropped, pseudo-labels on the central steps), a relabelling pass of 100 000
rows.

    python3 -m pip install torch
    python3 scripts/bench_reward.py [--dim 31] [--steps 50] [--pairs 1000] [--epochs 3]
"""

import argparse
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def member(dim):
    layers = []
    width = dim
    for _ in range(3):
        layers += [nn.Linear(width, 256), nn.LeakyReLU()]
        width = 256
    layers += [nn.Linear(width, 1), nn.Tanh()]
    return nn.Sequential(*layers)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--dim", type=int, default=31)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--pairs", type=int, default=1000)
    parser.add_argument("--epochs", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    ensemble = [member(args.dim) for _ in range(3)]
    params = [p for m in ensemble for p in m.parameters()]
    opt = torch.optim.Adam(params, lr=3e-4)
    n, h, d, batch = args.pairs, args.steps, args.dim, 128
    seg1 = torch.from_numpy(rng.uniform(-1, 1, (n, h, d)).astype(np.float32))
    seg2 = torch.from_numpy(rng.uniform(-1, 1, (n, h, d)).astype(np.float32))
    labels = torch.from_numpy((np.arange(n) % 2).astype(np.int64))

    def epoch():
        orders = [rng.permutation(n) for _ in ensemble]
        for start in range(0, n, batch):
            opt.zero_grad()
            loss = 0.0
            for m, order in zip(ensemble, orders):
                idx = torch.from_numpy(order[start:start + batch])
                r1 = m(seg1[idx]).sum(axis=1)
                r2 = m(seg2[idx]).sum(axis=1)
                logits = torch.cat([r1, r2], axis=-1)
                loss = loss + F.cross_entropy(logits, labels[idx])
            loss.backward()
            opt.step()

    epoch()
    started = time.perf_counter()
    for _ in range(args.epochs):
        epoch()
    epoch_s = (time.perf_counter() - started) / args.epochs

    rows = torch.from_numpy(rng.uniform(-1, 1, (100_000, d)).astype(np.float32))
    started = time.perf_counter()
    with torch.no_grad():
        r = sum(m(rows) for m in ensemble) / len(ensemble)
    relabel_s = time.perf_counter() - started
    assert r.shape[0] == 100_000

    # SURF: stored segments of h + 2 * 5 steps, crops of h +- 5, pseudo-labels at 0.99.
    window, crop, mu = 5, 5, 4
    stored = h + 2 * window
    lab1 = torch.from_numpy(rng.uniform(-1, 1, (batch, stored, d)).astype(np.float32))
    lab2 = torch.from_numpy(rng.uniform(-1, 1, (batch, stored, d)).astype(np.float32))
    lab_y = torch.from_numpy((np.arange(batch) % 2).astype(np.int64))
    un1 = torch.from_numpy(rng.uniform(-1, 1, (mu * batch, stored, d)).astype(np.float32))
    un2 = torch.from_numpy(rng.uniform(-1, 1, (mu * batch, stored, d)).astype(np.float32))

    def crop_mask(p):
        mask = np.zeros((p, 2, stored, 1), np.float32)
        for k in range(p):
            length = rng.integers(h - crop, min(h + crop, stored) + 1)
            for s in range(2):
                start = rng.integers(0, stored - length + 1)
                mask[k, s, start:start + length] = 1.0
        return torch.from_numpy(mask)

    def surf_iteration():
        opt.zero_grad()
        loss = 0.0
        for m in ensemble:
            a = torch.cat([lab1, un1])
            b = torch.cat([lab2, un2])
            mask = crop_mask(a.shape[0])
            ra, rb = m(a), m(b)
            cropped = torch.cat([(ra * mask[:, 0]).sum(1), (rb * mask[:, 1]).sum(1)], -1)
            with torch.no_grad():
                central = torch.cat([ra[:, window:window + h].sum(1),
                                     rb[:, window:window + h].sum(1)], -1)[batch:]
                prob = F.softmax(central, -1)
                conf, pseudo = prob.max(-1)
                keep = (conf >= 0.99).float()
            loss = loss + F.cross_entropy(cropped[:batch], lab_y)
            loss = loss + (F.cross_entropy(cropped[batch:], pseudo, reduction="none") * keep).mean()
        loss.backward()
        opt.step()

    surf_iteration()
    started = time.perf_counter()
    for _ in range(args.epochs):
        surf_iteration()
    surf_s = (time.perf_counter() - started) / args.epochs

    print(f"PyTorch {torch.__version__} reward ensemble (3 x 256, inputs {d}, segments of {h} "
          f"steps, 1 thread): PEBBLE epoch over {n} pairs {epoch_s:.3f} s; SURF iteration "
          f"(128 labelled + {mu * batch} unlabelled pairs per member) {surf_s:.3f} s; "
          f"relabelling 100000 rows {relabel_s:.3f} s")


if __name__ == "__main__":
    main()
