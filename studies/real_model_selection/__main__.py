"""How the real-world `ec_curve` model was chosen: candidate EC-aware models on selection splits.

    python -m studies.real_model_selection [--dataset data/real/dataset.h5] [--seeds 8 9 10 11]
        [--n-ec 1 2 3 4 5] [--candidates all] [--epochs 1000]

Every candidate predicts line stress as the monotone-cubic EC reference plus a learned correction,
stress = base(ε) + σ_max · gate · g(x), with g a small MLP whose output layer starts at zero (so an
untrained candidate is the reference). They differ in what g sees (x) and where the correction acts:
- inputs `u`: the strain relative to the last EC point, u = ε/ε_n, only (one curve for all textiles);
  `points`: u, the inner EC points' relative strains ε_i/ε_n and log ε_n (the textile's own shape);
  `points_slope`: those and the reference's end slope in units of σ_max/ε_n; `log_ec`: u and log e_i;
- gate `u` (everywhere, zero at zero strain) or `beyond` (max(u − 1, 0): only past the last point).

Training is full batch, Adam (AdamW where weight decay is set), lr 0.01, on the force MSE scaled by
the training force spread, over the stage's training pairs; scoring is the stage's (per test
textile, mean over its target trials, then over textiles). A plain PyTorch loop, so the selected
candidate (`u`, gate `u`, 2×8) lands near, not exactly on, the Lightning-trained `ec_curve` runs.
The default seeds 8–11 are a fold repetition the reported tables (seeds 0–3, and 4–7) do not use
(with 16 textiles every repetition tests each textile once: a selection repetition differs in its folds). Prints one line per
candidate and n_EC: mean ± std (ddof = 1) over seeds, the reference, and wins against it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
import torch

from elastic_context.data import real_samples as rs
from elastic_context.data.real_dataset import read_dataset


@dataclass(frozen=True)
class Candidate:
    inputs: str
    gate: str
    hidden: tuple[int, ...]
    weight_decay: float = 0.0


CANDIDATES = {
    "u-gate_u-8x8 (selected: ec_curve)": Candidate("u", "u", (8, 8)),
    "u-gate_u-8": Candidate("u", "u", (8,)),
    "u-beyond-8": Candidate("u", "beyond", (8,)),
    "u-beyond-16x16": Candidate("u", "beyond", (16, 16)),
    "points-gate_u-16x16": Candidate("points", "u", (16, 16)),
    "points-beyond-16x16": Candidate("points", "beyond", (16, 16)),
    "points-beyond-8-wd0.1": Candidate("points", "beyond", (8,), 0.1),
    "points_slope-beyond-8x8": Candidate("points_slope", "beyond", (8, 8)),
    "points_slope-gate_u-8-wd0.01": Candidate("points_slope", "u", (8,), 0.01),
    "log_ec-gate_u-8x8": Candidate("log_ec", "u", (8, 8)),
}


def pair_arrays(textile, context, target, n_ec: int, sigma_max: float, inputs: str) -> tuple[np.ndarray, ...]:
    strain = target.step_strain
    points_strain, _ = rs.ec_points(context, n_ec, sigma_max)
    last = points_strain[-1]
    base = rs.pchip_reference_stress(strain, context, n_ec, sigma_max)
    u = strain / last
    columns = [u]
    if inputs in ("points", "points_slope"):
        columns += [np.full_like(u, value) for value in points_strain[1:-1] / last] + [np.full_like(u, np.log(last))]
    if inputs == "points_slope":
        beyond = last * 1.01
        slope = (rs.pchip_reference_stress(np.array([beyond]), context, n_ec, sigma_max)[0] - sigma_max) / (beyond - last)
        columns.append(np.full_like(u, slope * last / sigma_max))
    if inputs == "log_ec":
        columns += [np.full_like(u, value) for value in np.log(context.ec[n_ec])]
    width = np.full(u.size, textile.width_m)
    return np.column_stack(columns), base, u, target.step_force, width


def tensors(pairs, n_ec, sigma_max, inputs) -> tuple[torch.Tensor, ...]:
    parts = [pair_arrays(t, c, g, n_ec, sigma_max, inputs) for t, c, g in pairs]
    return tuple(torch.as_tensor(np.concatenate([p[i] for p in parts]), dtype=torch.float32) for i in range(5))


STITCH_FOLDS = 4  # the stitch split's K (params.yaml train_real.stitch_folds)


def score(candidate: Candidate, textiles, seed: int, n_ec: int, sigma_max: float, epochs: int) -> tuple[float, float]:
    """(candidate MSE, monotone-cubic reference MSE) [N²] over the seed's unseen textiles."""
    torch.manual_seed(seed)
    train_ids, test_ids = rs.split_textiles(textiles, seed, STITCH_FOLDS)
    by_id = {t.sample_id: t for t in textiles}
    x, base, u, force, width = tensors(rs.training_pairs([by_id[i] for i in train_ids]), n_ec, sigma_max, candidate.inputs)
    mean, std = x.mean(0), x.std(0).clamp_min(1e-6)
    layers, size = [], x.shape[1]
    for hidden in candidate.hidden:
        layers += [torch.nn.Linear(size, hidden), torch.nn.ReLU()]
        size = hidden
    net = torch.nn.Sequential(*layers, torch.nn.Linear(size, 1))
    torch.nn.init.zeros_(net[-1].weight)
    torch.nn.init.zeros_(net[-1].bias)
    optimiser = torch.optim.AdamW(net.parameters(), lr=0.01, weight_decay=candidate.weight_decay)
    scale = force.std()

    def predict(x, base, u, width):
        gate = u if candidate.gate == "u" else torch.relu(u - 1)
        return width * (base + sigma_max * gate * net((x - mean) / std).squeeze(-1))

    for _ in range(epochs):
        optimiser.zero_grad()
        loss = (((predict(x, base, u, width) - force) / scale) ** 2).mean()
        loss.backward()
        optimiser.step()
    model, reference = [], []
    with torch.no_grad():
        for textile in (by_id[i] for i in test_ids):
            context, targets, _ = rs.test_pairs(textile)
            x, base, u, force, width = tensors([(textile, context, t) for t in targets], n_ec, sigma_max, candidate.inputs)
            model.append(float(((predict(x, base, u, width) - force) ** 2).mean()))
            reference.append(float(((width * base - force) ** 2).mean()))
    return float(np.mean(model)), float(np.mean(reference))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8, 12)))
    parser.add_argument("--n-ec", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--candidates", nargs="+", default=["all"], help=f"names of {list(CANDIDATES)}, or all")
    parser.add_argument("--epochs", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    textiles, meta = read_dataset(args.dataset)
    sigma_max = float(meta["sigma_max"])
    names = list(CANDIDATES) if args.candidates == ["all"] else args.candidates
    print(f"seeds {args.seeds}; force MSE [N²] on unseen textiles, mean ± std over seeds (ddof = 1)")
    print(f"{'candidate':36s} n_EC  {'candidate':>13s}  {'reference':>9s}  wins")
    for name in names:
        for n_ec in args.n_ec:
            scores = np.array([score(CANDIDATES[name], textiles, s, n_ec, sigma_max, args.epochs) for s in args.seeds])
            model, reference = scores[:, 0], scores[:, 1]
            print(f"{name:36s} {n_ec:4d}  {model.mean():6.2f} ± {model.std(ddof=1):4.2f}  {reference.mean():9.2f}  "
                  f"{int(np.sum(model < reference))}/{len(args.seeds)}", flush=True)


if __name__ == "__main__":
    main()
