#!/usr/bin/python3
"""Turn Google Benchmark JSON from bench_force_kernel (and optionally bench_machine)
into the markdown tables of docs/performance.md and a plot of ns per directed bond
against grid size, per layout and thread count, with this machine's
floors drawn:
  - divider floor: exact sqrt + divide per evaluated bond (bench_machine), each bond
    evaluated once = half of it per directed bond, per core;
  - CSR bandwidth floor: the CSR pass's bytes per node (bytes_per_node) over 28
    directed bonds per node, at the STREAM triad bandwidth (large arrays).

usage: bench/perf_report.py KERNEL.json [MACHINE.json] [--plot OUT.png]

Wall time is what the targets mean; on a shared machine the one-thread CPU time
(column "CPU ns/bond") is the steadier number and is printed next to it.
"""
import json
import re
import sys

UNIT = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}


def load(path):
    with open(path) as f:
        return json.load(f)


def parse(doc):
    rows = []
    for b in doc["benchmarks"]:
        if b.get("run_type", "iteration") != "iteration":
            continue
        m = re.match(r"BM_(\w+)(?:<([^>]*)>)?/(.*)", b["name"])
        if not m:
            continue
        targs = [t.strip() for t in (m.group(2) or "").split(",")]
        args = dict(re.findall(r"(\w+):(\d+)", m.group(3)))
        r = dict(bench=m.group(1), layout=targs[0].replace("Layout", ""),
                 sample=(targs[1].lower() if len(targs) > 1 else ""),
                 n=int(args.get("n", 0)), threads=int(args.get("threads", 1)),
                 wall_ns=b["real_time"] * UNIT[b["time_unit"]], cpu_ns=b["cpu_time"] * UNIT[b["time_unit"]])
        for k in ("ns_per_bond", "bonds_per_second", "bytes_per_node", "ns_per_ghost_node", "ghost_nodes",
                  "bytes_per_second", "broken"):
            if k in b:
                r[k] = b[k]
        if "bonds_per_second" in r:
            bonds = r["bonds_per_second"] * r["wall_ns"] * 1e-9
            r["cpu_ns_per_bond"] = r["cpu_ns"] / bonds if r["threads"] == 1 else None
        rows.append(r)
    return rows


def machine(doc):
    out = {}
    for b in doc["benchmarks"]:
        if b.get("run_type", "iteration") != "iteration":
            continue
        m = re.match(r"BM_StreamTriad/n:(\d+)/threads:(\d+)", b["name"])
        if m:
            out[("triad", int(m.group(1)), int(m.group(2)))] = b["bytes_per_second"] / 1e9
        m = re.match(r"BM_SqrtDivide/threads:(\d+)", b["name"])
        if m:
            out[("sqrtdiv", int(m.group(1)))] = b["ns_per_sqrt_divide_per_core"]
    return out


def fmt_cpu(r):
    v = r.get("cpu_ns_per_bond")
    return f"{v:.3f}" if v is not None else "–"


def main(argv):
    plot = None
    if "--plot" in argv:
        i = argv.index("--plot")
        plot = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    doc = load(argv[0])
    rows = parse(doc)
    mach = machine(load(argv[1])) if len(argv) > 1 else {}
    ctx = doc.get("context", {})
    print(f"Machine: {ctx.get('host_name', '?')}, {ctx.get('num_cpus', '?')} CPUs at "
          f"{ctx.get('mhz_per_cpu', '?')} MHz, load average {ctx.get('load_avg', '?')}, run {ctx.get('date', '?')}\n")
    key = lambda r: (r["sample"], r["layout"], r["n"], r["threads"])
    for bench, title in (("ForceAndDamage", "Force-and-damage pass"), ("TimeStep", "Full time step")):
        sel = sorted((r for r in rows if r["bench"] == bench), key=key)
        if not sel:
            continue
        print(f"**{title}**\n")
        print("| sample | layout | grid | threads | ns per directed bond | CPU ns/bond (1 thread) "
              "| directed bonds / s | bytes per node |")
        print("|---|---|---|---|---|---|---|---|")
        for r in sel:
            print(f"| {r['sample']} | {r['layout']} | {r['n']}×{r['n']} | {r['threads']} | "
                  f"{r['ns_per_bond']:.3f} | {fmt_cpu(r)} | {r['bonds_per_second'] / 1e9:.3f} G | "
                  f"{r['bytes_per_node']:.1f} |")
        print()
    sel = [r for r in rows if r["bench"] == "HaloPack"]
    if sel:
        print("**Halo pack + unpack (ux, uy; eight neighbours, one message each)**\n")
        print("| grid | ghost nodes | µs per exchange | ns per ghost node | GB/s |")
        print("|---|---|---|---|---|")
        for r in sorted(sel, key=lambda r: r["n"]):
            print(f"| {r['n']}×{r['n']} | {int(r['ghost_nodes'])} | {r['wall_ns'] / 1e3:.1f} | "
                  f"{r['ns_per_ghost_node']:.2f} | {r['bytes_per_second'] / 1e9:.1f} |")
        print()
    if mach:
        for k, v in sorted(mach.items(), key=str):
            if k[0] == "triad":
                print(f"- STREAM triad, {k[1]} doubles, {k[2]} thread(s): {v:.1f} GB/s")
            else:
                print(f"- exact sqrt + divide, {k[1]} thread(s): {v:.3f} ns per element per core")
    triads = [k for k in mach if k[0] == "triad"]
    nmax = max((k[1] for k in triads), default=None)
    big_triad = {k[2]: mach[k] for k in triads if k[1] == nmax}
    csr = [r for r in rows if r["bench"] == "ForceAndDamage" and r["layout"] == "Csr" and r["sample"] == "homogeneous"]
    if big_triad and csr:
        bpn = max(r["bytes_per_node"] for r in csr)
        print()
        for t, bw in sorted(big_triad.items()):
            floor = bpn / 28.0 / bw
            best = min((r["ns_per_bond"] for r in csr if r["threads"] == t), default=float("nan"))
            print(f"- CSR bandwidth floor, {t} thread(s): {bpn:.0f} bytes per node / 28 directed bonds / "
                  f"{bw:.1f} GB/s = {floor:.3f} ns per directed bond; best CSR {best:.3f} ({best / floor:.2f}x)")
    if plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(9, 5.5))
        sel = [r for r in rows if r["bench"] == "ForceAndDamage" and r["sample"] == "homogeneous"]
        for layout in sorted({r["layout"] for r in sel}):
            for t in sorted({r["threads"] for r in sel}):
                pts = sorted((r["n"] * r["n"], r["ns_per_bond"]) for r in sel
                             if r["layout"] == layout and r["threads"] == t)
                if pts:
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o",
                            linestyle="-" if t == 1 else "--", label=f"{layout}, {t} thread(s)")
        if ("sqrtdiv", 1) in mach:
            f = mach[("sqrtdiv", 1)]
            ax.axhline(f / 2, color="k", lw=0.8, ls=":", label=f"exact sqrt+div floor, each bond once, 1 core ({f / 2:.2f} ns)")
            ax.axhline(f / 4, color="gray", lw=0.8, ls=":", label=f"the same, 2 cores ({f / 4:.2f} ns)")
        if big_triad and csr:
            for t, bw in sorted(big_triad.items()):
                ax.axhline(bpn / 28.0 / bw, color="tab:red", lw=0.8, ls="-." if t == 1 else ":",
                           label=f"CSR bandwidth floor, {t} thread(s) ({bpn / 28.0 / bw:.2f} ns)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("nodes")
        ax.set_ylabel("wall ns per directed bond")
        ax.set_title("force-and-damage pass, m = 3, one material (bench_force_kernel)")
        ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        fig.savefig(plot, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1:])
