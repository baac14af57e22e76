#!/usr/bin/env python3
"""Plots of `perigrain scale` (scaling.json) and the performance model.

Writes, next to the JSON (or into --out):
  scaling_strong.png  measured strong scaling: speed-up and the time per step split
                      (interior bonds, halo wait, boundary bonds, integrate, reduce)
  scaling_weak.png    measured weak scaling efficiency
  scaling_model.png   the MODEL: strong speed-up and weak efficiency extrapolated to
                      1,024 ranks (1 thread each) from the measured numbers, with the
                      measured points on top
  scaling_model.json  the model's inputs (all measured) and its predictions

Model (per step, one rank of a px x py split, subdomain a x b nodes, ghost width g):
  t_bonds  = bonds_per_rank * c_bond                    c_bond: measured s per bond (1 rank, 1 thread)
  t_int    = nodes_per_rank * c_node                    c_node: measured integrate s per node
  t_halo   = n_msg * latency + halo_bytes / bandwidth   latency, bandwidth: measured MPI ping-pong
             halo_bytes = 16 B * (2 g (a + b) + 4 g^2)  (ux, uy of the edge strips and corners)
  t_red    = ceil(log2 R) * (latency + 2600 B / bandwidth)   one allreduce of 325 int64 (4 x 64 counts + 69 ExactSum digits)
  t_step   = max(f_in * t_bonds, t_halo) + (1 - f_in) * t_bonds + t_int + t_red
             f_in = (a - 2g)(b - 2g) / (a b): the interior bonds overlap the halo
"""
import argparse
import json
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def dims_create(r):
    """MPI_Dims_create(r, 2): the most square factor pair, larger first."""
    best = (r, 1)
    for p in range(1, int(math.isqrt(r)) + 1):
        if r % p == 0:
            best = (r // p, p)
    return best


def model_step(nodes_x, nodes_y, ranks, c_bond, bonds_per_node, c_node, latency, bandwidth, g):
    px, py = dims_create(ranks)
    if nodes_y > nodes_x:
        px, py = py, px
    a, b = nodes_x / px, nodes_y / py
    nodes = a * b
    t_bonds = nodes * bonds_per_node * c_bond
    t_int = nodes * c_node
    n_msg = (2 if px > 1 else 0) + (2 if py > 1 else 0) + (4 if px > 1 and py > 1 else 0)
    halo_bytes = 16.0 * (2 * g * ((a if py > 1 else 0) + (b if px > 1 else 0)) + (4 * g * g if px > 1 and py > 1 else 0))
    t_halo = (n_msg * latency + halo_bytes / bandwidth) if ranks > 1 else 0.0
    t_red = math.ceil(math.log2(ranks)) * (latency + 2600.0 / bandwidth) if ranks > 1 else 0.0
    f_in = max(0.0, (a - 2 * g) * (b - 2 * g) / (a * b)) if ranks > 1 else 1.0
    t = max(f_in * t_bonds, t_halo) + (1 - f_in) * t_bonds + t_int + t_red
    return t, {"bonds": t_bonds, "integrate": t_int, "halo": t_halo, "reduce": t_red, "interior_fraction": f_in}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("json")
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-ranks", type=int, default=1024)
    args = ap.parse_args()
    with open(args.json) as f:
        data = json.load(f)
    out = args.out or os.path.dirname(os.path.abspath(args.json))
    label = data.get("label") or ""
    machine = f"{data['machine']['cpu']}, {data['machine']['cores']} cores"
    comps = ["interior", "halo_wait", "boundary", "integrate", "reduce"]

    # --- measured strong scaling
    strong = data.get("strong", [])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for t in sorted({r["threads"] for r in strong}):
        runs = sorted([r for r in strong if r["threads"] == t], key=lambda r: r["ranks"])
        if runs and "speedup" in runs[0]:
            ax1.plot([r["ranks"] * t for r in runs], [r["speedup"] for r in runs], "o-", label=f"{t} thread(s)/rank")
    if strong:
        pmax = max(r["ranks"] * r["threads"] for r in strong)
        ax1.plot([1, pmax], [1, pmax], "k--", lw=0.8, label="ideal")
        ax1.set_xlabel("workers = ranks x threads")
        ax1.set_ylabel("speed-up vs 1 rank x 1 thread")
        ax1.set_title(f"strong scaling, {strong[0]['nx']} x {strong[0]['ny']} nodes (measured)")
        ax1.legend()
        runs = sorted(strong, key=lambda r: (r["threads"], r["ranks"]))
        names = [f"{r['ranks']}x{r['threads']}" for r in runs]
        bottom = [0.0] * len(runs)
        for c in comps:
            v = [1e3 * r["seconds_per_step"][c] for r in runs]
            ax2.bar(names, v, bottom=bottom, label=c)
            bottom = [b + x for b, x in zip(bottom, v)]
        ax2.set_xlabel("ranks x threads")
        ax2.set_ylabel("ms per step (max over ranks)")
        ax2.set_title("time per step, split")
        ax2.legend(fontsize=8)
    fig.suptitle(f"perigrain scale - {machine}" + (f" - {label}" if label else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "scaling_strong.png"), dpi=110)
    plt.close(fig)

    # --- measured weak scaling
    weak = data.get("weak", [])
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for t in sorted({r["threads"] for r in weak}):
        runs = sorted([r for r in weak if r["threads"] == t], key=lambda r: r["ranks"])
        if runs and "efficiency" in runs[0]:
            ax.plot([r["ranks"] * t for r in runs], [r["efficiency"] for r in runs], "o-", label=f"{t} thread(s)/rank")
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    ax.set_ylim(0, 1.2)
    ax.set_xlabel("workers = ranks x threads")
    ax.set_ylabel("weak efficiency (per-node time vs 1 worker)")
    ax.set_title("weak scaling (measured)", fontsize=10)
    ax.legend()
    fig.suptitle(f"perigrain scale - {machine}" + (f" - {label}" if label else ""), fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "scaling_weak.png"), dpi=110)
    plt.close(fig)

    # --- the model, fed by measured numbers
    base = next((r for r in strong if r["ranks"] == 1 and r["threads"] == 1), None)
    pp = next((r for r in strong + weak if "mpi_latency_s" in r), None)
    if base is None or pp is None:
        print("plot_scaling: no 1x1 run or no ping-pong (needs >= 2 ranks): no model")
        return
    s = base["seconds_per_step"]
    inputs = {
        "c_bond_s": (s["interior"] + s["boundary"]) / base["bonds"],
        "bonds_per_node": base["bonds"] / base["nodes"],
        "c_node_s": s["integrate"] / base["nodes"],
        "latency_s": pp["mpi_latency_s"],
        "bandwidth_Bps": pp["mpi_bandwidth_Bps"],
        "ghost": math.ceil(base.get("horizon_m", 3.0)),
        "strong_grid": [base["nx"], base["ny"]],
        "weak_grid_per_rank": None,
        "source": os.path.abspath(args.json),
    }
    wbase = next((r for r in weak if r["ranks"] == 1 and r["threads"] == 1), None)
    wg = wbase["nx"] if wbase else base["nx"]
    inputs["weak_grid_per_rank"] = [wg, wg]
    ranks = [2 ** k for k in range(0, int(math.log2(args.max_ranks)) + 1)]
    g = inputs["ghost"]
    par = (inputs["c_bond_s"], inputs["bonds_per_node"], inputs["c_node_s"], inputs["latency_s"],
           inputs["bandwidth_Bps"], g)
    t1, _ = model_step(base["nx"], base["ny"], 1, *par)
    strong_model, weak_model = [], []
    for r in ranks:
        t, parts = model_step(base["nx"], base["ny"], r, *par)
        strong_model.append({"ranks": r, "seconds_per_step": t, "speedup": t1 / t, "efficiency": t1 / t / r, **parts})
        px, py = dims_create(r)
        tw, parts = model_step(wg * px, wg * py, r, *par)
        tw1, _ = model_step(wg, wg, 1, *par)
        weak_model.append({"ranks": r, "seconds_per_step": tw, "efficiency": tw1 / tw, **parts})
    with open(os.path.join(out, "scaling_model.json"), "w") as f:
        json.dump({"model": __doc__.split("Model")[1].strip(), "inputs": inputs, "strong": strong_model,
                   "weak": weak_model}, f, indent=2)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.loglog(ranks, [m["speedup"] for m in strong_model], "-", color="tab:blue", label="model")
    ax1.loglog(ranks, ranks, "k--", lw=0.8, label="ideal")
    meas = sorted([r for r in strong if r["threads"] == 1 and "speedup" in r], key=lambda r: r["ranks"])
    ax1.loglog([r["ranks"] for r in meas], [r["speedup"] for r in meas], "o", color="tab:red", label="measured")
    ax1.set_xlabel("MPI ranks (1 thread each)")
    ax1.set_ylabel("speed-up")
    ax1.set_title(f"MODEL: strong scaling, {base['nx']} x {base['ny']} nodes", fontsize=10)
    ax1.legend()
    ax2.semilogx(ranks, [m["efficiency"] for m in weak_model], "-", color="tab:blue", label="model")
    measw = sorted([r for r in weak if r["threads"] == 1 and "efficiency" in r], key=lambda r: r["ranks"])
    ax2.semilogx([r["ranks"] for r in measw], [r["efficiency"] for r in measw], "o", color="tab:red", label="measured")
    ax2.set_ylim(0, 1.1)
    ax2.set_xlabel("MPI ranks (1 thread each)")
    ax2.set_ylabel("weak efficiency")
    ax2.set_title(f"MODEL: weak scaling, {wg} x {wg} nodes per rank", fontsize=10)
    ax2.legend()
    fig.suptitle("performance MODEL extrapolated from measured c_bond = {:.3g} ns/bond, latency = {:.3g} us, "
                 "bandwidth = {:.3g} GB/s ({})".format(1e9 * inputs["c_bond_s"], 1e6 * inputs["latency_s"],
                                                       1e-9 * inputs["bandwidth_Bps"], machine)
                 + (f" - {label}" if label else ""), fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "scaling_model.png"), dpi=110)
    plt.close(fig)
    print("plot_scaling: wrote scaling_strong.png, scaling_weak.png, scaling_model.png, scaling_model.json in " + out)


if __name__ == "__main__":
    main()
