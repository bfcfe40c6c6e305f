"""Check `jsbsim_rng` against JSBSim 1.1.13 itself: record turbulence, infer the normals.

Run with a Python that has ``jsbsim==1.1.13`` and numpy (not the project's JSBSim 1.3), in a
fresh process (1.1.13 keeps its turbulence filter history in process-wide statics):

    python -m venv /tmp/jsb113/venv && /tmp/jsb113/venv/bin/pip install jsbsim==1.1.13 numpy
    /tmp/jsb113/venv/bin/python validation/check_jsbsim_1113.py [--root DIR --model NAME]

It is a script, not a test: the test suite runs with JSBSim 1.3.

Default aircraft: a probe written to a temporary folder (no aerodynamics, a constant upward
force equal to its weight, so it coasts at ~100 ft/s; the noise does not depend on the airframe).
For the X8, write it with ``validation.jsbsim_model.write_aircraft`` and pass
``--root DIR --model x8`` (an aircraft whose systems draw random numbers of their own, such as
the wheel's c172x with its noisy autopilot sensor, shares the stream and fails the check).

The flight, one process, like the paper's evaluation: episode 1 (new FGFDMExec, seed S1 written
before run_ic, Milspec severity 6, no wind); write seed S2, ``reset_to_initial_conditions(0)``,
episode 2 with a steady horizontal wind (psi_w != 0); a reset without re-seeding, episode 3;
a new FGFDMExec without a seed, episode 4. For each frame it records in.V (vt-fps before the
frame), the altitude, psi_w, the NED turbulence and the body turbulence rates, and

1. inverts the u, v, w filters (after un-rotating by psi_w) to the normals JSBSim used and
   compares them with the port's stream, positioned by the port's rules (no search);
2. replays all six Milspec filters (u, v, w, p, q, r) from the port's normals, with the filter
   state carried across resets and FGFDMExec objects, and compares the NED velocities and
   the body rates with JSBSim's.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

os.environ.setdefault("JSBSIM_DEBUG", "0")
import jsbsim  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from jsbsim_rng import NORMALS_PER_FRAME, NORMALS_PER_RUN_IC, JSBSimNormals  # noqa: E402

DT = 0.01
W20, ROW = 75.0, 6  # severe: W20 = 75 ft/s, probability-of-exceedance row 6
POE_H = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0,
         75000.0, 80000.0)
POE = {1: (3.2, 2.2, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0),
       2: (4.2, 3.6, 3.3, 1.6, 0, 0, 0, 0, 0, 0, 0, 0),
       3: (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0, 0, 0, 0, 0),
       4: (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0, 0, 0),
       5: (11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1),
       6: (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),
       7: (18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2)}
TURB_NED = ("atmosphere/turb-north-fps", "atmosphere/turb-east-fps", "atmosphere/turb-down-fps")
TURB_PQR = ("atmosphere/p-turb-rad_sec", "atmosphere/q-turb-rad_sec", "atmosphere/r-turb-rad_sec")


def poe(row: int, h: float) -> float:
    """FGTable lookup, linear in h, clamped."""
    ys = POE[row]
    if h <= POE_H[0]:
        return ys[0]
    if h >= POE_H[-1]:
        return ys[-1]
    i = next(i for i in range(1, len(POE_H)) if h <= POE_H[i])
    f = (h - POE_H[i - 1]) / (POE_H[i] - POE_H[i - 1])
    return f * (ys[i] - ys[i - 1]) + ys[i - 1]


def scales(h: float):
    """L_u, L_w, sigma_u, sigma_w as FGWinds::Turbulence computes them."""
    h = max(h, 10.0)
    if h <= 1000:
        lu, lw = h / (0.177 + 0.000823 * h) ** 1.2, h
        sw = 0.1 * W20
        return lu, lw, sw / (0.177 + 0.000823 * h) ** 0.4, sw
    if h <= 2000:
        lu = lw = 1000 + (h - 1000.0) / 1000.0 * 750.0
        s = 0.1 * W20 + (h - 1000.0) / 1000.0 * (poe(ROW, h) - 0.1 * W20)
        return lu, lw, s, s
    return 1750.0, 1750.0, poe(ROW, h), poe(ROW, h)


def tl2b(phi, theta, psi):
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


class Milspec:
    """The six 1.1.13 Milspec filters; one instance = the process-wide static history."""

    def __init__(self):
        self.u = self.v = self.w = self.p = self.q = self.r = 0.0

    def step(self, n, V, h, b, T):
        lu, lw, su, sw = scales(h)
        sp, lp = 1.9 / math.sqrt(lw * b) * sw, math.sqrt(lw * b) / 2.6
        tu, tw, tp = lu / V, lw / V, lp / V
        tq, tr = 4 * b / math.pi / V, 3 * b / math.pi / V
        u = (1 - T / tu) * self.u + su * math.sqrt(2 * T / tu) * n[0]
        v = (1 - 2 * T / tu) * self.v + su * math.sqrt(4 * T / tu) * n[1]
        w = (1 - 2 * T / tw) * self.w + sw * math.sqrt(4 * T / tw) * n[2]
        p = (1 - T / tp) * self.p + sp * math.sqrt(2 * T / tp) * n[3]
        q = (1 - T / tq) * self.q + math.pi / 4 / b * (w - self.w)
        r = (1 - T / tr) * self.r + math.pi / 3 / b * (v - self.v)
        self.u, self.v, self.w, self.p, self.q, self.r = u, v, w, p, q, r


def infer(rec, prev):
    """Normals n_u, n_v, n_w from the recorded NED turbulence (prev: x_u, x_v, x_w before)."""
    out = []
    pu, pv, pw = prev
    for V, h, psiw, N, E, D in rec:
        c, s = math.cos(psiw), math.sin(psiw)
        xu, xv, xw = c * N - s * E, s * N + c * E, D
        lu, lw, su, sw = scales(h)
        tu, tw = lu / V, lw / V
        out.append(((xu - (1 - DT / tu) * pu) / (su * math.sqrt(2 * DT / tu)),
                    (xv - (1 - 2 * DT / tu) * pv) / (su * math.sqrt(4 * DT / tu)),
                    (xw - (1 - 2 * DT / tw) * pw) / (sw * math.sqrt(4 * DT / tw))))
        pu, pv, pw = xu, xv, xw
    return np.array(out), (pu, pv, pw)


PROBE = "jsbsim1113_probe"
PROBE_XML = """<?xml version="1.0"?>
<fdm_config name="jsbsim1113_probe" version="2.0" release="BETA">
<fileheader><author>x8jax validation</author><description>noise probe</description></fileheader>
<metrics><wingarea unit="FT2">8.0</wingarea><wingspan unit="FT">6.8898</wingspan>
<chord unit="FT">1.1</chord>
<location name="AERORP" unit="IN"><x>0</x><y>0</y><z>0</z></location>
<location name="EYEPOINT" unit="IN"><x>0</x><y>0</y><z>0</z></location>
<location name="VRP" unit="IN"><x>0</x><y>0</y><z>0</z></location></metrics>
<mass_balance><ixx unit="SLUG*FT2">1</ixx><iyy unit="SLUG*FT2">1</iyy><izz unit="SLUG*FT2">1</izz>
<emptywt unit="LBS">10</emptywt><location name="CG" unit="IN"><x>0</x><y>0</y><z>0</z></location>
</mass_balance>
<ground_reactions/>
<external_reactions><force name="hold" frame="LOCAL"><function><value>10.0</value></function>
<location unit="IN"><x>0</x><y>0</y><z>0</z></location>
<direction><x>0</x><y>0</y><z>-1</z></direction></force></external_reactions>
<aerodynamics/>
</fdm_config>
"""


def write_probe(root: str) -> str:
    folder = Path(root) / "aircraft" / PROBE
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{PROBE}.xml").write_text(PROBE_XML)
    return root


def new_exec(root: str, model: str):
    fdm = jsbsim.FGFDMExec(root)
    fdm.set_debug_level(0)
    fdm.set_dt(DT)  # before load_model
    if not fdm.load_model(model):
        raise RuntimeError(f"could not load {model} from {root}")
    for name, value in (("ic/h-sl-ft", 1968.5), ("ic/u-fps", 100.0), ("ic/v-fps", 0.0),
                        ("ic/w-fps", 0.0), ("ic/phi-rad", 0.0), ("ic/theta-rad", 0.0),
                        ("ic/psi-true-rad", 0.0), ("ic/p-rad_sec", 0.0), ("ic/q-rad_sec", 0.0),
                        ("ic/r-rad_sec", 0.0), ("ic/lat-geod-deg", 0.0), ("ic/long-gc-deg", 0.0)):
        fdm[name] = value
    fdm["atmosphere/turb-type"] = 3
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = W20
    fdm["atmosphere/turbulence/milspec/severity"] = ROW
    return fdm


def set_wind(fdm, north: float, east: float):
    fdm["atmosphere/wind-north-fps"] = north
    fdm["atmosphere/wind-east-fps"] = east
    fdm["atmosphere/wind-down-fps"] = 0.0
    fdm["atmosphere/psiw-rad"] = math.atan2(east, north) % (2 * math.pi)


def fly(fdm, frames: int):
    """Per frame: in.V, h, psi_w, NED turbulence; and phi, theta, psi, body turbulence rates."""
    rec, att = [], []
    for _ in range(frames):
        V, psiw = fdm["velocities/vt-fps"], fdm["atmosphere/psiw-rad"]
        fdm.run()
        rec.append((V, fdm["position/h-sl-ft"], psiw, *(fdm[n] for n in TURB_NED)))
        att.append((fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"],
                    *(fdm[n] for n in TURB_PQR)))
    return np.array(rec), np.array(att)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=None, help="FGFDMExec root (default: a temporary probe)")
    ap.add_argument("--model", default=PROBE)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--seeds", type=int, nargs=2, default=(4235, 9099))
    args = ap.parse_args()
    if args.root is None:
        with tempfile.TemporaryDirectory(prefix="jsbsim1113-") as tmp:
            args.root = write_probe(tmp)
            return check(args)
    return check(args)


def frames(stream: JSBSimNormals, count: int) -> np.ndarray:
    """(count, 4) normals of ``count`` frames with the turbulence active."""
    return stream.normals(NORMALS_PER_FRAME * count).reshape(count, NORMALS_PER_FRAME)


def check(args):
    print(f"JSBSim {jsbsim.__version__}, aircraft {args.model}, {args.frames} frames per episode")
    s1, s2, n = args.seeds[0], args.seeds[1], args.frames

    episodes = []  # (label, record, attitude, port normals)
    fdm = new_exec(args.root, args.model)
    fdm["simulation/randomseed"] = s1
    stream = JSBSimNormals(s1)  # writing the seed restarts the stream
    fdm.run_ic()
    stream.normals(NORMALS_PER_RUN_IC)
    set_wind(fdm, 0.0, 0.0)
    b = fdm["metrics/bw-ft"]
    episodes.append((f"ep1 seed {s1} (new FGFDMExec)", *fly(fdm, n), frames(stream, n)))

    fdm["simulation/randomseed"] = s2
    stream = JSBSimNormals(s2)
    fdm.reset_to_initial_conditions(0)
    stream.normals(NORMALS_PER_RUN_IC)
    set_wind(fdm, -12.0, 20.0)
    episodes.append((f"ep2 seed {s2} written before reset, steady wind", *fly(fdm, n),
                     frames(stream, n)))

    fdm.reset_to_initial_conditions(0)
    stream.normals(NORMALS_PER_RUN_IC)
    set_wind(fdm, 0.0, 0.0)
    episodes.append(("ep3 reset without re-seeding (stream continues)", *fly(fdm, n),
                     frames(stream, n)))

    fdm = new_exec(args.root, args.model)
    stream = JSBSimNormals(0)  # a new FGFDMExec: seed 0 (engine state 1)
    fdm.run_ic()
    stream.normals(NORMALS_PER_RUN_IC)
    set_wind(fdm, 0.0, 0.0)
    episodes.append(("ep4 new FGFDMExec, no seed written", *fly(fdm, n), frames(stream, n)))

    prev = (0.0, 0.0, 0.0)  # fresh process: the static filter history is zero
    filters = Milspec()
    worst_n = worst_v = worst_r = 0.0
    for label, rec, att, normals in episodes:
        inferred, prev = infer(rec, prev)
        dn = float(np.abs(inferred - normals[:, :3]).max())
        ned, pqr = [], []
        for (V, h, psiw, *_), (phi, theta, psi, *_), nn in zip(rec, att, normals):
            filters.step(nn, V, h, b, DT)
            c, s = math.cos(psiw), math.sin(psiw)
            ned.append((c * filters.u + s * filters.v, -s * filters.u + c * filters.v, filters.w))
            pqr.append(tl2b(phi, theta, psi) @ np.array(
                (c * filters.p + s * filters.q, -s * filters.p + c * filters.q, filters.r)))
        dv = float(np.abs(np.array(ned) - rec[:, 3:6]).max())
        dr = float(np.abs(np.array(pqr) - att[:, 3:6]).max())
        first = rec[0, 3:6]
        print(f"{label}:\n  first-frame turbulence NED {np.round(first, 2)} ft/s,"
              f" rms {np.sqrt((rec[:, 3:6] ** 2).mean(axis=0)).round(2)} ft/s\n"
              f"  max |inferred - port| normals (u, v, w) {dn:.2e};"
              f" replayed filters: NED {dv:.2e} ft/s, body rates {dr:.2e} rad/s")
        worst_n, worst_v, worst_r = max(worst_n, dn), max(worst_v, dv), max(worst_r, dr)
    print(f"ALL: max abs difference normals {worst_n:.2e}, turbulence velocity {worst_v:.2e} ft/s,"
          f" turbulence rates {worst_r:.2e} rad/s")
    ok = worst_n < 1e-8 and worst_v < 1e-8 and worst_r < 1e-8
    print("MATCH" if ok else "MISMATCH")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
