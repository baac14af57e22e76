"""The figures of PeriGrain's outputs, with matplotlib: crack maps of n(x) and the
stress-strain curve in the form of the paper's Fig. 2. Used by the scripts the driver
and `perigrain study` run (share/perigrain/run/figures.py, study/figures.py); from
Python: `perigrain.figures.crack_map_figure(perigrain.load_run(dir))`.

Figures are matplotlib Figure objects (no pyplot, no GUI backend is chosen here);
save_figure writes each format to a temporary name and renames it.
"""
import math
import os

import numpy as np

# Every figure that shows n(x) (crack.png, the study's crack maps) uses this colour map and scale:
# inferno reversed, pale for a bond or two broken, black at neighbours / 2 broken bonds
# and beyond (a node on a straight crack line loses up to 11 of its 28 bonds at m = 3;
# more only in fragments).
DAMAGE_CMAP = "inferno_r"
MATRIX_TONE = "#cdcdcd"
GRAIN_TONE = "#e6cda0"
VOID_TONE = "#ffffff"
NOTCH_TONE = "#1f77b4"
DAMAGE_LABEL = "node damage $n(x)$ (broken bonds)"


def damage_vmax(neighbours):
    """Top of the n(x) colour scale for a horizon family of `neighbours` bonds."""
    return max(1, int(neighbours) // 2)


def damage_norm(neighbours):
    from matplotlib.colors import Normalize

    return Normalize(vmin=0, vmax=damage_vmax(neighbours))


def crack_rgba(phase, damage, neighbours):
    """(ny, nx, 4) colours of the crack map, one per node, row 0 at the bottom: matrix
    grey, grains tan, voids white, damaged nodes (n > 0) by DAMAGE_CMAP on the common
    scale."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba

    phase = np.asarray(phase)
    damage = np.asarray(damage)
    rgba = np.empty(phase.shape + (4,))
    rgba[...] = to_rgba(MATRIX_TONE)
    rgba[phase == 1] = to_rgba(GRAIN_TONE)
    rgba[phase == 255] = to_rgba(VOID_TONE)
    hit = damage > 0
    rgba[hit] = colormaps[DAMAGE_CMAP](damage_norm(neighbours)(damage[hit]))
    return rgba


def draw_crack_map(ax, fields, damage, notch=None, title=None, colorbar=True, neighbours=None):
    """The crack map of `damage` ((ny, nx) n(x)) on `fields`' grid into axes `ax`:
    one image pixel per node (interpolation 'none': vector formats keep the grid)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.patches import Patch

    nb = neighbours or fields.neighbours or 28
    ax.imshow(crack_rgba(fields.phase, damage, nb), origin="lower", extent=fields.extent, interpolation="none")
    handles = [Patch(fc=MATRIX_TONE, label="matrix"), Patch(fc=GRAIN_TONE, label="grain")]
    if notch:
        length, y = notch
        ax.plot([0, length], [y, y], color=NOTCH_TONE, lw=2, solid_capstyle="butt")
        handles.append(Patch(fc=NOTCH_TONE, label="notch"))
    unit = fields.units.get("length", "D")
    ax.set_xlabel(f"$x$ ({unit})")
    ax.set_ylabel(f"$y$ ({unit})")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85)
    if colorbar:
        from matplotlib import colormaps

        sm = ScalarMappable(norm=damage_norm(nb), cmap=colormaps[DAMAGE_CMAP])
        ax.figure.colorbar(sm, ax=ax, extend="max", label=DAMAGE_LABEL, shrink=0.85)
    return ax


def run_title(run):
    s = run.summary or {}
    phi = s.get("phi_target", (run.scene or {}).get("sample", {}).get("grains", {}).get("phi"))
    psi = s.get("psi")
    parts = []
    if phi is not None:
        parts.append(rf"$\phi$ = {phi:g}")
    if psi is not None:
        parts.append(rf"$\psi$ = {psi:g}")
    if "grain_damage_d" in s:
        parts.append(f"$d$ = {s['grain_damage_d']:.3f}")
    return ", ".join(parts)


def crack_map_figure(run, snapshot=-1):
    """A Figure with the crack map of one snapshot of `run` (default: the final state),
    sized so that every node is at least one pixel at the dpi it returns."""
    from matplotlib.figure import Figure

    f = run.fields
    snap = f.snapshot(snapshot)
    aspect = f.ny / f.nx
    width = 6.4
    fig = Figure(figsize=(width, max(2.5, 0.82 * width * aspect + 0.9)), layout="constrained")
    ax = fig.add_subplot()
    title = run_title(run)
    if snapshot not in (-1, len(f) - 1):
        title += f" (step {snap.step}, strain {snap.strain:.3g})"
    draw_crack_map(ax, f, snap.damage, notch=run.notch, title=title)
    dpi = max(150, math.ceil(f.nx / (0.7 * width)), math.ceil(f.ny / (0.82 * width * aspect)))
    return fig, dpi


def loading_peaks(events):
    """Indices of the loading peaks: the first snap-back trigger after each start of
    loading (the start, an elastic jump or an equilibrium); later triggers of the same
    relaxation are not peaks of the quasi-static response."""
    peaks, loading = [], True
    for i, e in enumerate(events):
        if e in ("start", "elastic_jump", "equilibrium"):
            loading = True
        elif e == "snapback" and loading:
            peaks.append(i)
            loading = False
    return peaks


def draw_stress_strain(ax, history, method="snapback", sigma_m=None, units="nondimensional", raw=True):
    """The paper's Fig. 2 form: the linear ramp from the origin to the first loading
    peak, the loading peaks before each snap-back (the envelope), the equilibria the
    relaxations end in, and the raw grip reaction faint behind them."""
    e = history["strain"].to_numpy(float)
    s = history["stress_over_sigma_m"].to_numpy(float)
    ev = history["event"].fillna("").astype(str).to_list()
    shown = list(range(len(s)))  # the rows that set the y range (not the raw reaction's swings)
    if method == "event":
        # One row per broken bond: "break" rows are critical states reached by loading (the
        # quasi-static envelope), "snapback" rows the breaks of an avalanche at fixed load.
        ax.plot(np.r_[0.0, e], np.r_[0.0, s], "-", color="tab:blue", lw=0.5, alpha=0.3,
                label="every state (avalanches included)")
        br = [i for i, x in enumerate(ev) if x == "break"]
        ax.plot(np.r_[0.0, e[br]], np.r_[0.0, s[br]], "o-", ms=2.5, lw=1.2, color="tab:red",
                label="envelope: breaks under rising load")
    else:
        if raw:
            ax.plot(e, s, "-", color="tab:blue", lw=0.5, alpha=0.3, label="grip reaction (dynamic)")
        peaks = loading_peaks(ev)
        eq = [i for i, x in enumerate(ev) if x == "equilibrium"]
        if peaks:
            ramp = [i for i in eq if i < peaks[0]] + [peaks[0]]
            ax.plot(np.r_[0.0, e[ramp]], np.r_[0.0, s[ramp]], "-", color="0.3", lw=1.0, label="linear ramp")
            ax.plot(e[peaks], s[peaks], "o-", ms=3.5, lw=1.3, color="tab:red", label="envelope: loading peaks")
        ax.plot(e[eq], s[eq], "s", ms=3.5, mfc="white", mec="k", mew=0.9, label="equilibria after relaxation")
        if ev and ev[-1] in ("final", "disconnected", "stopped", "no_stiffness"):
            ax.plot(e[-1:], s[-1:], "x", color="k", ms=5, label=f"end ({ev[-1]})")
        shown = peaks + eq + [len(s) - 1]
    ax.set_xlabel(r"applied strain $\varepsilon$")
    ax.set_ylabel(r"$\sigma/\sigma_m$")
    ax.axhline(0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlim(left=0)
    if shown:
        lo, hi = float(np.nanmin(s[shown])), float(np.nanmax(s[shown]))
        ax.set_ylim(min(0.0, lo) - 0.05 * (hi - min(0.0, lo)), 1.12 * hi)
    if units == "SI" and sigma_m:
        sec = ax.secondary_yaxis("right", functions=(lambda v: v * sigma_m / 1e6, lambda v: v * 1e6 / sigma_m))
        sec.set_ylabel(r"$\sigma$ (MPa)")
    ax.legend(fontsize=7, loc="upper right")
    return ax


def stress_strain_figure(run):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    s = run.summary or {}
    method = (run.scene or {}).get("solver", {}).get("method", "snapback")
    draw_stress_strain(ax, run.history, method=method, sigma_m=s.get("sigma_m"), units=run.units)
    ax.set_title(run_title(run), fontsize=10)
    return fig, 150


def save_figure(fig, base, formats=("png", "svg"), dpi=150):
    """Writes base.<format> for each format through a temporary name (a reader never
    sees half a file). Returns the paths written."""
    out = []
    for fmt in formats:
        path = f"{base}.{fmt}"
        tmp = path + ".tmp"
        try:
            fig.savefig(tmp, format=fmt, dpi=dpi, metadata=_metadata(fmt))
            os.replace(tmp, path)
        except OSError as e:
            if os.path.exists(tmp):
                os.remove(tmp)
            # The figure's name, not the temporary one, in what the caller reports.
            raise OSError(e.errno, e.strerror, path) from e
        out.append(path)
    return out


def _metadata(fmt):
    # No creation dates: the same outputs give the same files; no creator block
    # (the library's name and version) either.
    if fmt == "svg":
        return {"Date": None, "Creator": None}
    if fmt == "pdf":
        return {"CreationDate": None, "ModDate": None}
    if fmt == "png":
        return {"Software": None}
    return None
