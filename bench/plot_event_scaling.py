#!/usr/bin/env python3
"""The event solver's cost per broken bond against the grid, from bench_event_solver's JSON.

    bench_event_solver --benchmark_filter='BM_EventSolve<GridStencilLayout>' \
        --benchmark_out=out/bench_event.json --benchmark_out_format=json
    python3 bench/plot_event_scaling.py out/bench_event.json docs/figures/event_scaling.png

Prints the markdown table of docs/performance.md ("Event solver") and draws, log-log
against the unknowns: seconds per event, nnz(L), and seconds per event per factor entry.
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

MIB = 1024.0 * 1024.0


def cases(path, layout):
    with open(path) as f:
        data = json.load(f)
    rows = [b for b in data["benchmarks"] if b.get("run_type", "iteration") == "iteration"
            and b["name"].startswith("BM_EventSolve<%s>" % layout)]
    return sorted(rows, key=lambda b: b["unknowns"]), data.get("context", {})


def table(rows):
    print("| nodes | unknowns | nnz(L) | factor (MiB) | estimate (MiB) | max RSS (MiB) | factorisation (s) "
          "| per event (ms) | ns per factor entry | downdate (ms) | backward pass (ms) | residual check (ms) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for b in rows:
        side = b["name"].split("nodes_per_side:")[1].split("/")[0]
        print("| %s × %s | %d | %.3g M | %.0f | %.0f | %.0f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |" % (
            side, side, b["unknowns"], b["factor_nonzeros"] / 1e6, b["factor_bytes"] / MIB,
            b["estimate_bytes"] / MIB, b["max_rss_bytes"] / MIB, b["factorize_seconds"],
            1e3 * b["s_per_event"], b["ns_per_factor_entry"], 1e3 * b["downdate_s_per_event"],
            1e3 * b["backward_s_per_event"], 1e3 * b["check_s_per_event"]))


def plot(rows, out):
    n = [b["unknowns"] for b in rows]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].loglog(n, [b["s_per_event"] for b in rows], "o-", label="wall seconds per event")
    ax[0].loglog(n, [b["factor_nonzeros"] * 1e-9 for b in rows], "s--", label="nnz(L) × 1 ns")
    ax[0].loglog(n, [b["backward_s_per_event"] for b in rows], "^:", label="backward pass per event")
    ax[0].loglog(n, [b["downdate_s_per_event"] for b in rows], "v:", label="downdate per event")
    ax[0].set_xlabel("unknowns n")
    ax[0].set_ylabel("seconds")
    ax[0].set_title("cost per broken bond")
    ax[0].legend(fontsize=8)
    ax[0].grid(True, which="both", alpha=0.3)
    ax[1].semilogx(n, [b["ns_per_factor_entry"] for b in rows], "o-")
    ax[1].set_ylim(bottom=0)
    ax[1].set_xlabel("unknowns n")
    ax[1].set_ylabel("ns per event per entry of L")
    ax[1].set_title("per-event cost relative to the factor")
    ax[1].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    rows, _ = cases(sys.argv[1], sys.argv[3] if len(sys.argv) > 3 else "GridStencilLayout")
    if not rows:
        sys.exit("no BM_EventSolve cases in " + sys.argv[1])
    table(rows)
    plot(rows, sys.argv[2])


if __name__ == "__main__":
    main()
