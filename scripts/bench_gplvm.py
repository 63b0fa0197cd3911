#!/usr/bin/env python3
"""The peers of `auc bench learner`, on the same synthetic partial feedback.

    python3 -m pip install "gpytorch==1.15.*" "torch==2.15.*"   # torch 2.16 dropped torch.jit.script, which gpytorch 1.15 needs
    cargo xtask auc bench learner --out target/bench-learner
    python3 scripts/bench_gplvm.py target/bench-learner

Reads `results.json` and the data files written by `auc bench learner` (`data-<N>-<seed>.json` for
the smooth task, `data-<task>-<N>-<seed>.json` for the others; errors in units of each PDP's
scale, as ours) and runs, for every task and size, on
the same samples:

1. GPyTorch's multitask GP in Hadamard form (ICM: an RBF kernel on time times a rank-2
   IndexKernel over PDPs), exact, trained on the observed entries only, 300 Adam steps at 0.05,
   on every seed: its RMSE on the hidden entries and on the whole trajectory grid, and the
   coverage of its 95 % band (latent function, noise not added), beside our ICM's.
2. GPyTorch 1.15's Bayesian GPLVM recipe (VariationalLatentVariable with a N(0, I) prior,
   whitened VariationalStrategy with Cholesky q(u), a batch of one GP per PDP, ScaleKernel(RBF
   ARD), Gaussian likelihood per PDP), minibatch 100, one latent sample per iteration, Adam at
   the same step size and for the same number of iterations as our GPLVM, missing targets masked
   (`observation_nan_policy("fill")`), on the first seed of each N: the mean time per SVI
   iteration and the RMSE on the hidden entries (the posterior mean of each sample's latent
   pushed through the GPs).

Then prints the comparison with our numbers. Torch runs on one thread, as ours does.
"""

import json
import math
import os
import sys
import time

import torch
import gpytorch
from gpytorch.models.gplvm.latent_variable import VariationalLatentVariable
from gpytorch.models.gplvm.bayesian_gplvm import BayesianGPLVM
from gpytorch.variational import CholeskyVariationalDistribution, VariationalStrategy
from gpytorch.priors import NormalPrior

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)


def task_of(row):
    """The synthetic task of a row of `results.json` (rows written before there were several
    name none: the smooth task)."""
    return row.get("generator", "smooth")


def data_name(generator, n, seed):
    """The file `auc bench learner` wrote (the smooth task's files keep their old names)."""
    if generator == "smooth":
        return f"data-{n}-{seed}.json"
    return f"data-{generator}-{n}-{seed}.json"


def load(folder):
    with open(os.path.join(folder, "results.json")) as f:
        ours = json.load(f)
    data = {}
    for row in ours["rows"]:
        generator = task_of(row)
        for seed in row["seeds"]:
            with open(os.path.join(folder, data_name(generator, row["samples"], seed))) as f:
                data[(generator, row["samples"], seed)] = json.load(f)
    return data, ours


def scale_of(data):
    """Each PDP's scale on the task: errors are in these units, as ours are."""
    return data.get("scale", [1.0] * 4)


def targets(data):
    n, d = len(data["samples"]), 4
    y = torch.full((n, d), float("nan"))
    for i, s in enumerate(data["samples"]):
        for k, v in s["targets"].items():
            y[i, int(k)] = v
    return y


class BGPLVM(BayesianGPLVM):
    def __init__(self, n, data_dim, latent_dim, n_inducing, x_init):
        self.n_samples = n
        self.batch_shape = torch.Size([data_dim])
        inducing = torch.randn(data_dim, n_inducing, latent_dim)
        q_u = CholeskyVariationalDistribution(n_inducing, batch_shape=self.batch_shape)
        q_f = VariationalStrategy(self, inducing, q_u, learn_inducing_locations=True)
        prior_mean = torch.zeros(n, latent_dim)
        prior_x = NormalPrior(prior_mean, torch.ones_like(prior_mean))
        x = VariationalLatentVariable(n, data_dim, latent_dim, x_init, prior_x)
        super().__init__(x, q_f)
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=self.batch_shape)
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=latent_dim, batch_shape=self.batch_shape),
            batch_shape=self.batch_shape)

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    def _get_batch_idx(self, batch_size, generator):
        return torch.randperm(self.n_samples, generator=generator)[:batch_size]


def standardise(y):
    """Per PDP: centre the mean of its given targets (0 where none is), scale their standard
    deviation (1 where fewer than two are given or they do not spread: a PDP named rarely)."""
    count = (~torch.isnan(y)).sum(dim=0)
    mean = torch.where(count > 0, torch.nanmean(y, dim=0), torch.zeros(y.shape[1]))
    centred = y - mean
    std = torch.sqrt(torch.nanmean(centred ** 2, dim=0))
    std = torch.where((count >= 2) & (std > 1e-9), std, torch.ones(y.shape[1]))
    return centred / std, mean, std


def pca_init(y_std, latent_dim):
    filled = torch.nan_to_num(y_std, nan=0.0)
    u, s, v = torch.pca_lowrank(filled, q=latent_dim, center=False)
    x = filled @ v[:, :latent_dim]
    return x / x.std(dim=0)


def bench_bgplvm(data, ours):
    y = targets(data)
    n, d = y.shape
    q, m, batch = ours["sizes"][3], ours["sizes"][2], ours["sizes"][0]
    iterations = ours["iterations"]
    lr = ours["configs"][0]["learning_rate"]
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    y_std, mean, std = standardise(y)
    model = BGPLVM(n, d, q, m, torch.nn.Parameter(pca_init(y_std, q)))
    likelihood = gpytorch.likelihoods.GaussianLikelihood(batch_shape=model.batch_shape)
    optimizer = torch.optim.Adam([{"params": model.parameters()}, {"params": likelihood.parameters()}], lr=lr)
    elbo = gpytorch.mlls.VariationalELBO(likelihood, model, num_data=n)
    model.train()
    likelihood.train()
    with gpytorch.settings.observation_nan_policy("fill"):
        def step():
            index = model._get_batch_idx(batch, generator)
            optimizer.zero_grad()
            sample = model.sample_latent_variable()
            output = model(sample[index])
            loss = -elbo(output, y_std[index].T).sum()
            loss.backward()
            optimizer.step()
        for _ in range(20):
            step()
        start = time.perf_counter()
        for _ in range(iterations - 20):
            step()
        ms = (time.perf_counter() - start) * 1e3 / (iterations - 20)
    model.eval()
    with torch.no_grad():
        f = model(model.X.q_mu).mean.T  # [N, D]
        pred = f * std + mean
    hidden = data["hidden"]
    truth = data["truth_samples"]
    scale = scale_of(data)
    se = sum(((pred[i, k].item() - truth[i][k]) / scale[k]) ** 2 for i, k in hidden)
    return ms, math.sqrt(se / len(hidden))


class Hadamard(gpytorch.models.ExactGP):
    def __init__(self, x, task, y, likelihood):
        super().__init__((x, task), y, likelihood)
        self.mean_module = gpytorch.means.ConstantMean()
        self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel())
        self.task_covar_module = gpytorch.kernels.IndexKernel(num_tasks=4, rank=2)

    def forward(self, x, task):
        covar = self.covar_module(x).mul(self.task_covar_module(task))
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), covar)


def bench_icm(data):
    # GPyTorch draws random numbers while it trains (e.g. the IndexKernel's initial factors):
    # seeded per data set, a run of the script repeats its figures.
    torch.manual_seed(data["seed"])
    duration = data["duration"]
    y = targets(data)
    y_std, mean, std = standardise(y)
    xs, tasks, ys = [], [], []
    for i, s in enumerate(data["samples"]):
        for k in s["targets"]:
            xs.append(s["t"] / duration)
            tasks.append(int(k))
            ys.append(y_std[i, int(k)].item())
    x = torch.tensor(xs).unsqueeze(-1)
    task = torch.tensor(tasks).unsqueeze(-1)
    target = torch.tensor(ys)
    likelihood = gpytorch.likelihoods.GaussianLikelihood()
    model = Hadamard(x, task, target, likelihood)
    model.train()
    likelihood.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=0.05)
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(likelihood, model)
    for _ in range(300):
        optimizer.zero_grad()
        loss = -mll(model(x, task), target)
        loss.backward()
        optimizer.step()
    model.eval()

    def predict(times):
        t = torch.tensor(times).unsqueeze(-1) / duration
        out = torch.zeros(len(times), 4)
        sd = torch.zeros(len(times), 4)
        with torch.no_grad():
            for k in range(4):
                f = model(t, torch.full((len(times), 1), k, dtype=torch.long))
                out[:, k] = f.mean * std[k] + mean[k]
                sd[:, k] = f.variance.clamp_min(0).sqrt() * std[k]
        return out, sd

    sample_times = [s["t"] for s in data["samples"]]
    at_samples, sd_samples = predict(sample_times)
    scale = scale_of(data)
    se = sum(((at_samples[i, k].item() - data["truth_samples"][i][k]) / scale[k]) ** 2 for i, k in data["hidden"])
    hidden = math.sqrt(se / len(data["hidden"]))
    inside = sum(abs(at_samples[i, k].item() - data["truth_samples"][i][k]) <= 1.96 * sd_samples[i, k].item()
                 for i, k in data["hidden"])
    hidden_coverage = inside / len(data["hidden"])
    grid, sd_grid = predict(data["grid"])
    cells = [(j, k) for j in range(len(data["grid"])) for k in range(4)]
    se = sum(((grid[j, k].item() - data["truth_grid"][j][k]) / scale[k]) ** 2 for j, k in cells)
    trajectory = math.sqrt(se / len(cells))
    inside = sum(abs(grid[j, k].item() - data["truth_grid"][j][k]) <= 1.96 * sd_grid[j, k].item() for j, k in cells)
    return hidden, trajectory, inside / len(cells), hidden_coverage


def mean(values):
    return sum(values) / len(values)


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    folder = args[0] if args else "target/bench-learner"
    data, ours = load(folder)
    sizes = ours["sizes"]
    it = ours["iterations"]
    for row in ours["rows"]:
        n, seeds = row["samples"], row["seeds"]
        generator = task_of(row)
        figures = [bench_icm(data[(generator, n, seed)]) for seed in seeds]
        methods = {m["method"]: m for m in row["methods"]}
        icm = methods["ICM, one noise"]
        print(f"{generator} task, N = {n}, seeds {seeds[0]}–{seeds[-1]} (errors in units of each PDP's scale)")
        print(f"{'':34} {'trajectory RMSE':>16} {'hidden RMSE':>12} {'traj. coverage':>15} {'hidden coverage':>16}")
        for name, m in methods.items():
            print(f"{'AUC ' + name:34} {mean(m['trajectory_rmse']):>16.4f} {mean(m['hidden_rmse']):>12.4f} "
                  f"{mean(m['trajectory_coverage']):>15.3f} {m['hidden_coverage']:>16.3f}")
        print(f"{'GPyTorch multitask (ICM) GP':34} {mean([f[1] for f in figures]):>16.4f} {mean([f[0] for f in figures]):>12.4f} "
              f"{mean([f[2] for f in figures]):>15.3f} {mean([f[3] for f in figures]):>16.3f}")
        ratios = [ours_t / theirs[1] for ours_t, theirs in zip(icm["trajectory_rmse"], figures)]
        print("GPyTorch ICM trajectory RMSE per seed: " + " ".join(f"{f[1]:.4f}" for f in figures))
        print(f"our ICM with one noise (GPyTorch's model) / GPyTorch's ICM, trajectory RMSE per seed: min {min(ratios):.3f}, mean {mean(ratios):.3f}, max {max(ratios):.3f}")
        gplvm = methods["GPLVM"]["trajectory_rmse"]
        theirs = [f[1] for f in figures]
        below = sum(a < b for a, b in zip(gplvm, theirs))
        print(f"AUC GPLVM (the defaults) / GPyTorch's ICM, mean trajectory RMSE: {mean(gplvm) / mean(theirs):.3f}x, "
              f"below it on {below} of {len(seeds)} seeds")
        if "--skip-bgplvm" not in sys.argv:
            ms, bgplvm_hidden = bench_bgplvm(data[(generator, n, seeds[0])], ours)
            print(f"GPyTorch Bayesian GPLVM, seed {seeds[0]} (B = {sizes[0]}, J = 1, M = {sizes[2]}, Q = {sizes[3]}, {it} iterations): "
                  f"{ms:.3f} ms per SVI iteration (ours {row['ms_per_iteration'][0]:.3f}: {ms / row['ms_per_iteration'][0]:.1f}x), "
                  f"hidden RMSE {bgplvm_hidden:.4f} (ours, this seed: {methods['GPLVM']['hidden_rmse'][0]:.4f})")
        print()


if __name__ == "__main__":
    main()
