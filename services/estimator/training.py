"""Offline learning of the RBFN (paper §III-B) with torch: k-means initialisation, then Adam on SmoothL1(e_k).

Defaults are the authors' (../shared/notes/published-code.md): q = 256 units, k-means on up to 36 k
samples (2 inits, 100 iterations), σ_i = rms distance to the centre × √2 × 10, centres and widths
trainable, SmoothL1 with β = 5e-4 (torch's default β = 1 acts like MSE at these speeds and was much
worse), Adam lr 0.01, 50 epochs, batch 512.
"""

from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from services.estimator import core
from services.estimator.model import RBFNModel
from services.estimator.samples import Samples
from schemas.tasks import task_spec


class TrainConfig(BaseModel):
    q: int = Field(256, ge=1, description="number of Gaussian units")
    representation: Literal["relative", "absolute"] = Field("relative", description="φ of eq. 7, or [x; r] (ablation)")
    angular_scale: Literal["none", "length"] = Field(
        "none", description="length: learn the angular Jacobian columns per metre of object (J = J' diag(s), "
                            "core.dof_scales; the journal version); none: the paper's J(φ)")
    epochs: int = Field(50, ge=1)
    batch_size: int = Field(512, ge=1)
    lr: float = Field(0.01, gt=0, description="Adam learning rate")
    smooth_l1_beta_m_s: float = Field(5e-4, gt=0, description="SmoothL1 transition point, m/s")
    kmeans_max_samples: int = Field(36_000, ge=1, description="k-means runs on a random subset of this size")
    kmeans_inits: int = Field(2, ge=1)
    kmeans_iters: int = Field(100, ge=1)
    width_scale: float = Field(10.0, gt=0, description="σ_i = rms distance to centre i × √2 × width_scale")
    val_fraction: float = Field(0.1, ge=0, lt=1, description="share of samples held out for validation "
                                                              "when no separate validation data is given")
    seed: int = 0
    threads: int = Field(1, ge=1, description="torch CPU threads; on a loaded machine more threads were 50x slower "
                                               "(OpenMP oversubscription), so 1 by default")
    error_floor_m_s: float = Field(1e-3, ge=0, description="samples with ‖ẋ‖ below this are left out of the relative error")


def _nearest(data, centres):
    """Index of the nearest centre per row (‖x − c‖² up to the constant ‖x‖², by one matrix product)."""
    return ((centres * centres).sum(1) - 2.0 * data @ centres.T).argmin(1)


def kmeans(data, k: int, iters: int, inits: int, generator):
    """Lloyd's k-means with k-means++ seeding, best of `inits` by inertia. data (N, d) tensor → (centres, labels)."""
    import torch

    best = None
    for _ in range(inits):
        first = torch.randint(len(data), (1,), generator=generator)
        centres = [data[first[0]]]
        d2 = ((data - centres[0]) ** 2).sum(1)
        for _ in range(1, k):
            pick = torch.multinomial(d2 / d2.sum() if d2.sum() > 0 else torch.ones_like(d2), 1, generator=generator)[0]
            centres.append(data[pick])
            d2 = torch.minimum(d2, ((data - data[pick]) ** 2).sum(1))
        c = torch.stack(centres)
        for _ in range(iters):
            labels = _nearest(data, c)
            sums = torch.zeros_like(c).index_add_(0, labels, data)
            counts = torch.bincount(labels, minlength=k).to(data.dtype)
            filled = counts > 0
            new = c.clone()
            new[filled] = sums[filled] / counts[filled, None]
            if torch.allclose(new, c):
                break
            c = new
        labels = _nearest(data, c)
        inertia = float(((data - c[labels]) ** 2).sum())
        if best is None or inertia < best[0]:
            best = (inertia, c, labels)
    return best[1], best[2]


def initial_centres_widths(phi: np.ndarray, cfg: TrainConfig, generator):
    """μ by k-means on a subset; σ_i = rms distance of unit i's members × √2 × width_scale (a shared
    fallback for units with fewer than two members)."""
    import torch

    data = torch.as_tensor(phi, dtype=torch.float32)
    if len(data) > cfg.kmeans_max_samples:
        data = data[torch.randperm(len(data), generator=generator)[: cfg.kmeans_max_samples]]
    k = min(cfg.q, len(data))
    centres, labels = kmeans(data, k, cfg.kmeans_iters, cfg.kmeans_inits, generator)
    sq = ((data - centres[labels]) ** 2).sum(1)
    counts = torch.bincount(labels, minlength=k).float()
    ms = torch.zeros(k).index_add_(0, labels, sq) / counts.clamp(min=1)
    fallback = sq.mean()
    ms = torch.where(counts >= 2, ms, fallback)
    ms = torch.where(ms > 0, ms, fallback if fallback > 0 else torch.tensor(1.0))
    widths = ms.sqrt() * math.sqrt(2.0) * cfg.width_scale
    if k < cfg.q:  # fewer samples than units: repeat centres so the model keeps its declared size
        reps = torch.arange(cfg.q) % k
        centres, widths = centres[reps], widths[reps]
    return centres, widths


def _module(centres, widths, m: int, n: int, l: int):
    import torch
    from torch import nn

    class RBFN(nn.Module):
        def __init__(self):
            super().__init__()
            self.centres = nn.Parameter(centres.clone())
            self.widths = nn.Parameter(widths.clone())
            self.weights = nn.Parameter(torch.zeros(m * n * l, len(centres)))

        def forward(self, phi, r_dot):
            # ‖φ − μ‖² expanded into matrix products: much faster to differentiate than torch.cdist
            d2 = ((phi * phi).sum(1, keepdim=True) - 2.0 * phi @ self.centres.T
                  + (self.centres * self.centres).sum(1)).clamp_min(0.0)
            theta = torch.exp(-d2 / self.widths.square())
            vec = (theta @ self.weights.T).view(-1, m, n, l)          # vec(J_k): index i·l + j
            return torch.einsum("bkij,bi->bkj", vec, r_dot)

    return RBFN()


def evaluate(model: RBFNModel, samples: Samples, floor_m_s: float = 1e-3) -> dict:
    """Mean (and median) relative error ‖ẋ − Ĵṙ‖ / ‖ẋ‖ over samples with ‖ẋ‖ > floor_m_s."""
    pred = model.predict_x_dot(samples.x, samples.ends_pos, samples.ends_quat, samples.r_dot)
    errs, keep = core.relative_errors(samples.x_dot, pred, floor_m_s)
    return {"relative_error": float(errs.mean()) if len(errs) else float("nan"),
            "median_relative_error": float(np.median(errs)) if len(errs) else float("nan"),
            "samples": int(keep.sum()), "samples_below_floor": int((~keep).sum())}


def split(samples: Samples, fraction: float, seed: int) -> tuple[Samples, Samples | None]:
    if fraction <= 0:
        return samples, None
    order = np.random.default_rng(seed).permutation(len(samples))
    n_val = max(1, int(round(fraction * len(samples))))
    return samples.subset(np.sort(order[n_val:])), samples.subset(np.sort(order[:n_val]))


def train_rbfn(samples: Samples, cfg: TrainConfig = TrainConfig(), val: Samples | None = None,
               progress: bool = True) -> tuple[RBFNModel, dict]:
    """Fit an RBFN to `samples` (all of it; hold out with `split` first if wanted). Returns the model
    and a report with the training and validation relative errors and the time taken."""
    import torch
    from tqdm import tqdm

    t0, cpu0 = time.perf_counter(), time.process_time()
    torch.set_num_threads(cfg.threads)
    gen = torch.Generator().manual_seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    spec = task_spec(samples.task)
    m, l, n = samples.x.shape[1], samples.x.shape[2], samples.r_dot.shape[1]
    if l != spec.l or n != spec.n:
        raise ValueError(f"data has l={l}, n={n}; task {samples.task} has l={spec.l}, n={spec.n}")

    represent = core.REPRESENTATIONS[cfg.representation]
    phi = torch.as_tensor(represent(samples.x, samples.ends_pos, samples.ends_quat), dtype=torch.float32)
    scales = (core.dof_scales(core.object_length_estimate(samples.x, samples.ends_pos), spec.angular_mask)
              if cfg.angular_scale == "length" else 1.0)
    r_dot = torch.as_tensor(samples.r_dot * scales, dtype=torch.float32)   # ṙ' = diag(s) ṙ: ẋ = J' ṙ' 
    x_dot = torch.as_tensor(samples.x_dot, dtype=torch.float32)

    centres, widths = initial_centres_widths(phi.numpy(), cfg, gen)
    t_kmeans = time.perf_counter() - t0
    net = _module(centres, widths, m, n, l)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    loss_fn = torch.nn.SmoothL1Loss(beta=cfg.smooth_l1_beta_m_s)

    bar = tqdm(range(cfg.epochs), desc=f"train rbfn-{samples.task}", unit="epoch", disable=not progress)
    for _ in bar:
        order = torch.randperm(len(phi), generator=gen)
        total, batches = 0.0, 0
        for s in range(0, len(order), cfg.batch_size):
            b = order[s:s + cfg.batch_size]
            loss = loss_fn(net(phi[b], r_dot[b]), x_dot[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item()
            batches += 1
        bar.set_postfix(loss=f"{total / batches:.2e}")

    with torch.no_grad():
        weights = net.weights.detach().view(m, n * l, -1).double().numpy()  # rows (k, i·l + j) → W_k
        model = RBFNModel(task=samples.task, representation=cfg.representation,
                          centres=net.centres.detach().double().numpy(),
                          widths=net.widths.detach().abs().double().numpy(), weights=weights)
    model.meta = {"l": l, "angular_scale": cfg.angular_scale, "config": cfg.model_dump(), "data": dict(samples.source),
                  "train_samples": len(samples), "objects": samples.objects()}
    report = {"train": evaluate(model, samples, cfg.error_floor_m_s),
              "val": evaluate(model, val, cfg.error_floor_m_s) if val is not None and len(val) else None,
              "kmeans_s": round(t_kmeans, 2), "train_s": round(time.perf_counter() - t0, 2),
              "train_cpu_s": round(time.process_time() - cpu0, 2)}
    model.meta.update({"train_relative_error": report["train"]["relative_error"],
                       "val_relative_error": report["val"]["relative_error"] if report["val"] else None,
                       "train_s": report["train_s"]})
    return model, report
