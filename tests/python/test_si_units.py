#!/usr/bin/python3
"""A tiny SI scene against the same physics in nondimensional units: every output in
the units it names. history.csv (time in s, released_energy in J/m), fields.h5 and
fields.xmf (times in s, lengths in m), summary.json (its *_units keys), the header of
scene.resolved.toml, the strain-rate warning (in 1/s, on stderr and in summary.json),
`run --check` (sigma_m in Pa, kappa in J/m, dt in s, the preset's rate in 1/s), and an
unstable run's message and diagnostic.json (m, m/s, N/m, J/m, s).

The scales are powers of two (D = 2^-10 m, Em = 2^30 Pa, rho = 2^10 kg/m^3, so the time
unit is 2^-20 s and the energy unit 2^10 J/m): every conversion is exact.

    test_si_units.py PERIGRAIN_BIN WORK_DIR
"""
import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

from common import SI, SMALL, check, require, run

require("numpy", "pandas", "h5py")
import h5py  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

TIME, LENGTH, ENERGY, STRESS = 2.0**-20, 2.0**-10, 2.0**10, 2.0**30
# A loading rate fast enough for the lag warning: 1e-4 per time unit, 1e-4 * 2^20 per second.
FAST = 1e-4


def check_history(nd, si):
    # round_trip: the 17 digits read back as the very doubles written (pandas' default parser may not)
    a = pd.read_csv(os.path.join(nd, "history.csv"), float_precision="round_trip")
    b = pd.read_csv(os.path.join(si, "history.csv"), float_precision="round_trip")
    check(list(a.columns) == list(b.columns) and len(a) == len(b), "the same history rows")
    check(np.array_equal(b["time"], a["time"] * TIME), "history.csv time in seconds")
    check(np.array_equal(b["released_energy"], a["released_energy"] * ENERGY), "history.csv released_energy in J/m")
    for c in ("step", "strain", "stress_over_sigma_m", "broken_matrix", "snapbacks"):
        check(np.array_equal(a[c], b[c]), f"history.csv {c}: the same numbers in both systems")


def xmf_times(d):
    root = ET.parse(os.path.join(d, "fields.xmf")).getroot()
    info = {i.get("Name"): i.get("Value") for i in root.findall("./Domain/Information")}
    return [float(g.find("Time").get("Value")) for g in root.findall("./Domain/Grid/Grid")], info


def check_fields(nd, si):
    ta, ia = xmf_times(nd)
    tb, ib = xmf_times(si)
    check(len(ta) == len(tb) >= 2, "snapshots in both XDMF files")
    check(tb == [t * TIME for t in ta], f"fields.xmf times in seconds: {tb[:3]} vs {ta[:3]}")
    check((ia["time_units"], ib["time_units"]) == ("D*sqrt(rho_m/E_m)", "s"), "fields.xmf time units")
    check((ia["length_units"], ib["length_units"]) == ("D", "m"), "fields.xmf length units")
    with h5py.File(os.path.join(nd, "fields.h5"), "r") as a, h5py.File(os.path.join(si, "fields.h5"), "r") as b:
        check(b.attrs["unit_system"] == "SI" and b.attrs["time_units"] == "s", "fields.h5 SI attributes")
        check(np.array_equal(b["coordinates"][()], a["coordinates"][()] * LENGTH), "fields.h5 coordinates in metres")
        for k in (x for x in a if x.startswith("snapshot_")):
            check(b[k].attrs["time"] == a[k].attrs["time"] * TIME, f"fields.h5 {k}: time in seconds")
            check(b[k].attrs["strain"] == a[k].attrs["strain"], f"fields.h5 {k}: the same strain")


def check_summary(nd, si):
    a = json.load(open(os.path.join(nd, "summary.json")))
    b = json.load(open(os.path.join(si, "summary.json")))
    check(a["state_checksum"] == b["state_checksum"], "the same physics")
    check((a["units"], b["units"]) == ("nondimensional", "SI"), "summary units")
    check((b["time_units"], b["stress_units"], b["energy_units"]) == ("s", "Pa", "J/m"), "summary.json SI unit names")
    check(b["time"] == a["time"] * TIME and b["dt"] == a["dt"] * TIME, "summary.json time and dt in seconds")
    check(b["sigma_m"] == a["sigma_m"] * STRESS, "summary.json sigma_m in Pa")
    check(b["kappa"] == a["kappa"] * ENERGY and b["released_energy"] == a["released_energy"] * ENERGY,
          "summary.json kappa and released_energy in J/m")
    check(b["peak_stress_over_sigma_m"] == a["peak_stress_over_sigma_m"], "stress ratios are unit-free")
    return a, b


def rate_warning(lines):
    w = [x for x in lines if x.startswith("loading.strain_rate = ")]
    check(len(w) == 1, f"one strain-rate warning in {lines}")
    return w[0]


def check_warnings(sa, sb, err_nd, err_si):
    wa, wb = rate_warning(sa["warnings"]), rate_warning(sb["warnings"])
    si_rate = repr(FAST / TIME)  # the shortest decimal, as the warning writes it
    check(wb.startswith(f"loading.strain_rate = {si_rate} 1/s:"), f"SI warning names the rate in 1/s: {wb}")
    check(re.search(r"use strain_rate <= \S+ 1/s$", wb) is not None, f"SI warning's advice in 1/s: {wb}")
    check(wa.startswith(f"loading.strain_rate = {FAST!r}:") and "1/s" not in wa, f"nondimensional warning: {wa}")
    # The limit it advises is the same rate in the two systems (each to 2 digits).
    la = float(re.search(r"<= (\S+)$", wa).group(1))
    lb = float(re.search(r"<= (\S+) 1/s$", wb).group(1))
    check(abs(lb * TIME / la - 1) < 0.05, f"the advised limits agree: {la} per time unit, {lb} 1/s")
    check(f"perigrain run: warning: {wb}" in err_si, "the SI warning on stderr as in summary.json")
    ra = [x for x in sa["accuracy"] if x.startswith("loading.strain_rate = ")]
    rb = [x for x in sb["accuracy"] if x.startswith("loading.strain_rate = ")]
    check(len(ra) == len(rb) == 1 and rb[0].startswith(f"loading.strain_rate = {FAST / TIME:.6g} 1/s ")
          and " 1/s" not in ra[0], f"summary.json accuracy: the rate in the scene's units: {ra} {rb}")
    check(f"perigrain run: warning: {wa}" in err_nd, "the warning on stderr as in summary.json")


def check_resolved(nd, si):
    a = open(os.path.join(nd, "scene.resolved.toml")).read()
    b = open(os.path.join(si, "scene.resolved.toml")).read()
    check("# Units: SI." in b.split("\n[")[0] and "# Units: nondimensional." in a.split("\n[")[0],
          "scene.resolved.toml's header names its units")
    check(re.search(r'^system = "SI"', b, re.M) is not None, "scene.resolved.toml keeps units.system")
    m = re.search(r"^strain_rate = (\S+)", b, re.M)
    check(m is not None and float(m.group(1)) == FAST / TIME, f"scene.resolved.toml strain_rate in 1/s: {m and m.group(0)}")


def check_check_output(perigrain, sets):
    cmd = [perigrain, "run", "--check"]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    check(p.returncode == 0, f"run --check: exit {p.returncode}\n{p.stderr}")
    out = p.stdout
    check(re.search(r"^units +SI; the values below are in solver units", out, re.M) is not None, f"units line:\n{out}")
    check(re.search(r"^sigma_m +\S+ = \S+ Pa", out, re.M) is not None, f"sigma_m in Pa:\n{out}")
    check(re.search(r"^kappa +\S+ = \S+ J/m", out, re.M) is not None, f"kappa in J/m:\n{out}")
    check(re.search(r"^dt_crit .*dt = \S+ = \S+ s ", out, re.M) is not None, f"dt in s:\n{out}")
    check(re.search(r"^warning +loading\.strain_rate = \S+ 1/s:", out, re.M) is not None, f"warning in 1/s:\n{out}")


def check_instability(perigrain, work, env):
    """dt = 1.8 dt_crit (forced): the energy check stops both runs at the same step and node;
    the SI run's diagnostic.json holds the same numbers times their scales, and its message
    quotes them in SI units."""
    dirs = {}
    for name, sets in (("nd", SMALL), ("si", SMALL + SI)):
        d = os.path.join(work, f"unstable_{name}")
        cmd = [perigrain, "run", "--out", d, "--no-figures", "--quiet", "--set", "solver.dt_factor=1.8", "--set",
               "solver.force_dt=true"]
        for x in sets:
            cmd += ["--set", x]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        check(p.returncode == 3, f"{' '.join(cmd)}: exit {p.returncode}, not 3 (unstable)\n{p.stderr}")
        dirs[name] = json.load(open(os.path.join(d, "diagnostic.json")))
        check(f"perigrain run: {dirs[name]['message']}\n" in p.stderr, f"the message on stderr:\n{p.stderr}")
    a, b = dirs["nd"], dirs["si"]
    check((a["kind"], a["step"], a["node"]) == (b["kind"], b["step"], b["node"]), f"the same blow-up: {a} {b}")
    velocity, force = LENGTH / TIME, STRESS * LENGTH
    for key, scale in (("position", LENGTH), ("displacement", LENGTH), ("velocity", velocity), ("force", force)):
        check(b[key] == [x * scale for x in a[key]], f"diagnostic.json {key}: {b[key]} vs {a[key]} x {scale}")
    for key, scale in (("kinetic_energy", ENERGY), ("grip_work", ENERGY), ("dt", TIME)):
        check(b[key] == a[key] * scale, f"diagnostic.json {key}: {b[key]} vs {a[key]} x {scale}")
    check(any(x != 0 for x in b["force"]), f"a force that is not zero: {b['force']}")
    want = {"position": "m", "displacement": "m", "velocity": "m/s", "force": "N/m (per unit thickness)",
            "kinetic_energy": "J/m", "grip_work": "J/m", "dt": "s"}
    check(b["units"] == want, f"diagnostic.json SI units: {b['units']}")
    check(a["units"]["force"] == "E_m*D (per unit thickness)", f"nondimensional force unit: {a['units']}")
    m = b["message"]
    check("E_m" not in m and "D*sqrt" not in m and ") D " not in m, f"no solver unit in the SI message: {m}")
    ke = re.search(r"kinetic energy (\S+) J/m exceeds", m)
    v = re.search(r"with v = \((\S+), (\S+)\) m/s", m)
    dt = re.search(r"\(dt = (\S+) s = ", m)
    pos = re.search(r"at \((\S+), (\S+)\) m with", m)
    check(ke and v and dt and pos, f"the SI message quotes energy, velocity, dt and position in SI: {m}")
    close = lambda text, value, digits: abs(float(text) - value) <= digits * abs(value)  # noqa: E731
    check(close(ke.group(1), b["kinetic_energy"], 1e-5) and close(dt.group(1), b["dt"], 1e-5),
          f"the message's energy and dt are diagnostic.json's: {m}")
    check(all(close(v.group(i + 1), b["velocity"][i], 5e-3) for i in range(2)), f"the message's velocity: {m}")
    check(all(close(pos.group(i + 1), b["position"][i], 1e-5) for i in range(2)), f"the message's position: {m}")


def main():
    perigrain, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    nd, si = os.path.join(work, "nd"), os.path.join(work, "si")
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="passive")

    def loud(d, sets):  # not --quiet: the warnings go to stderr
        cmd = [perigrain, "run", "--out", d, "--no-figures"]
        for s in sets:
            cmd += ["--set", s]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        check(p.returncode == 0, f"{' '.join(cmd)}: exit {p.returncode}\n{p.stderr}")
        return p.stderr

    err_nd = loud(nd, SMALL + [f"loading.strain_rate={FAST!r}"])
    si_sets = SMALL + SI + [f"loading.strain_rate={FAST / TIME!r}"]
    err_si = loud(si, si_sets)
    check_history(nd, si)
    check_fields(nd, si)
    sa, sb = check_summary(nd, si)
    check_warnings(sa, sb, err_nd, err_si)
    check_resolved(nd, si)
    check_check_output(perigrain, si_sets)
    check_instability(perigrain, work, env)
    print("SI units: history.csv, fields.h5/.xmf, summary.json, scene.resolved.toml, warnings, run --check and "
          "an instability's message and diagnostic.json")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
