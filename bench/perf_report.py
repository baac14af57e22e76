#!/usr/bin/python3
"""Turn Google Benchmark JSON from bench_force_kernel (and optionally bench_machine)
into the markdown table of docs/performance.md and a plot of ns per directed bond
against grid size, per layout and thread count, with this machine's floors drawn.

usage: bench/perf_report.py KERNEL.json [MACHINE.json] [--plot OUT.png]
"""
import json
import re
import sys


def load(path):
    with open(path) as f:
        return json.load(f)


def kernel_rows(doc):
    rows = []
    for b in doc["benchmarks"]:
        m = re.match(r"BM_ForceAndDamage<(\w+)>/n:(\d+)/threads:(\d+)", b["name"])
        if not m or b.get("run_type", "iteration") != "iteration":
            continue
        rows.append(dict(layout=m.group(1), n=int(m.group(2)), threads=int(m.group(3)),
                         ns_per_bond=b["ns_per_bond"], bonds_per_second=b["bonds_per_second"],
                         bytes_per_node=b["bytes_per_node"], ms=b["real_time"]))
    return rows


def machine(doc):
    out = {}
    for b in doc["benchmarks"]:
        if b["name"].startswith("BM_StreamTriad"):
            m = re.match(r"BM_StreamTriad/n:(\d+)/threads:(\d+)", b["name"])
            out[("triad", int(m.group(1)), int(m.group(2)))] = b["bytes_per_second"] / 1e9
        if b["name"].startswith("BM_SqrtDivide"):
            m = re.match(r"BM_SqrtDivide/threads:(\d+)", b["name"])
            out[("sqrtdiv", int(m.group(1)))] = b["ns_per_sqrt_divide_per_core"]
    return out


def main(argv):
    plot = None
    if "--plot" in argv:
        i = argv.index("--plot")
        plot = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    rows = kernel_rows(load(argv[0]))
    mach = machine(load(argv[1])) if len(argv) > 1 else {}
    ctx = load(argv[0]).get("context", {})
    print(f"Machine: {ctx.get('host_name', '?')}, {ctx.get('num_cpus', '?')} CPUs at "
          f"{ctx.get('mhz_per_cpu', '?')} MHz, run {ctx.get('date', '?')}\n")
    print("| layout | grid | threads | ns per directed bond | directed bonds / s | bytes per node |")
    print("|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["layout"], r["n"], r["threads"])):
        print(f"| {r['layout']} | {r['n']}×{r['n']} | {r['threads']} | {r['ns_per_bond']:.3f} | "
              f"{r['bonds_per_second'] / 1e9:.3f} G | {r['bytes_per_node']:.1f} |")
    if mach:
        print()
        for k, v in sorted(mach.items(), key=str):
            if k[0] == "triad":
                print(f"- STREAM triad, {k[1]} doubles, {k[2]} thread(s): {v:.1f} GB/s")
            else:
                print(f"- exact sqrt + divide, {k[1]} thread(s): {v:.3f} ns per element per core")
    if plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(8, 5))
        for layout in sorted({r["layout"] for r in rows}):
            for t in sorted({r["threads"] for r in rows}):
                pts = sorted((r["n"] * r["n"], r["ns_per_bond"]) for r in rows
                             if r["layout"] == layout and r["threads"] == t)
                if pts:
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o",
                            linestyle="-" if t == 1 else "--", label=f"{layout}, {t} thread(s)")
        if ("sqrtdiv", 1) in mach:
            f = mach[("sqrtdiv", 1)]
            ax.axhline(f, color="k", lw=0.8, ls=":", label=f"sqrt+div floor per core, every directed bond ({f:.2f} ns)")
            ax.axhline(f / 2, color="gray", lw=0.8, ls=":", label=f"sqrt+div floor per core, each bond once ({f / 2:.2f} ns)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("nodes")
        ax.set_ylabel("wall ns per directed bond")
        ax.set_title("force-and-damage pass, m = 3")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plot, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1:])
