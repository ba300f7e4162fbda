# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Membrane closed forms against the thick-shell finite-element results
#
# Section 3.1 of the publication explains the blastocyst's behaviour with an
# incompressible spherical membrane (reference radius R_0, thickness h_0) in
# equal biaxial tension, log strain eps, stretch lambda = e^eps:
#
# * elastic [Eqs. 13-17]: sigma = 2 E eps, p = 2 (h_0/R_0) sigma / lambda^3,
#   with a pressure maximum p_m/E = 4/(3e) h_0/R_0 at eps = 1/3;
# * viscous [Eqs. 22-23]: d(sigma)/dt + sigma/t_c = 2 E d(eps)/dt, t_c = 3 mu/(2E).
#
# Here the finite-element model (the blastocyst alone, no zona) is made thin,
# h_0/R_0 = 0.05/1.025, and compared with both: the elastic p(eps) against
# Eq. 13 and against the exact thick-sphere (Hencky) integral of docs/model.md §7;
# the viscous run's membrane stress sigma = p lambda^3 / (2 h_0/R_0) against
# Eq. 22 integrated along the run's own eps(t).  eps is the mid-surface strain,
# from the cavity volume and incompressibility.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The report is left in `REPORT`.
#
#     .venv/bin/python demos/demo_membrane.py            # 46 x 2 elements
#     .venv/bin/python demos/demo_membrane.py --quick    # 8 x 1 elements (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_membrane.py --quick

# %%
import argparse
import math
import os
from pathlib import Path

import numpy as np
from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics.closed_forms import hencky_sphere_pressure, membrane_pressure
from hatching_fenicsx.notebook import show
from hatching_fenicsx import run  # a run into its folder (simulation/job.py), overwriting the demo's last

# %% [markdown]
# ## Parameters

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")  # 8 x 1 elements instead of 46 x 2
OUT = Path("results/demo_membrane")  # the runs' folders and membrane.png

# %% [markdown]
# Run as a script, the command line overrides them (`--quick`, `--out DIR`); a
# notebook's kernel runs this cell too, and its own arguments (`-f kernel.json`)
# are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="membrane closed forms (Eqs. 13-17, 22-24) vs thick-shell FE",
                                     allow_abbrev=False)
    parser.add_argument("--quick", action="store_true", default=QUICK, help="8 x 1 elements (what the tests run)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, OUT = args.quick, args.out

# %% [markdown]
# ## The thin shell and the membrane's kinematics
#
# The blastocyst's inner radius R_i = 1 and outer radius R_s = 1.05; the
# calculation stops at eps = 0.3, below the pressure maximum at eps = 1/3 (a
# pressure-driven quasi-static run cannot pass it).

# %%
R_I, R_S = 1.0, 1.05
H0, R0 = R_S - R_I, 0.5 * (R_I + R_S)
EPS_END = 0.3


def mid_strain(volume_ratio):
    """eps of the mid-surface from the cavity volume (incompressible wall)."""
    a3 = R_I**3 * np.asarray(volume_ratio)
    return np.log(np.cbrt(a3 + R0**3 - R_I**3) / R0)


def volume_ratio_at(eps: float) -> float:
    return ((R0 * math.exp(eps)) ** 3 - R0**3 + R_I**3) / R_I**3


def membrane_stress(pressure, eps):
    """sigma = p lambda^3 / (2 h0/R0): the membrane stress that balances p [Eq. 13 solved for sigma]."""
    return np.asarray(pressure) * np.exp(3 * np.asarray(eps)) / (2 * H0 / R0)


def viscous_membrane_along(times, eps, E: float, mu: float):
    """Eq. 22 integrated exactly for a piecewise-linear eps(t), from sigma = 0."""
    tc = 1.5 * mu / E
    sigma = [0.0]
    for k in range(1, len(times)):
        dt = times[k] - times[k - 1]
        rate = (eps[k] - eps[k - 1]) / dt
        decay = math.exp(-dt / tc)
        sigma.append(sigma[-1] * decay + 2 * E * rate * tc * (1 - decay))
    return np.array(sigma)


comm = MPI.COMM_WORLD
mesh = ["mesh.n_meridian=8", "mesh.n_thickness=1"] if QUICK else ["mesh.n_meridian=46", "mesh.n_thickness=2"]
common = [*mesh, f"geometry.R_s={R_S}", f"run.volume_end={volume_ratio_at(EPS_END)}"]

# %% [markdown]
# ## Elastic: p(eps) of the thin thick-shell, Eq. 13 and the Hencky integral

# %%
elastic = run(P.load("thick-sphere", common), OUT / "elastic", comm=comm, overwrite=True, progress=False).history
p_fe = np.array([r["pressure"] for r in elastic])
V = np.array([r["volume_ratio"] for r in elastic])
eps = mid_strain(V)
p_membrane = np.array([membrane_pressure(e, 1.0, H0 / R0) for e in eps])
p_thick = np.array([hencky_sphere_pressure(v, [R_I, R_S], [1.0]) for v in V])
pick = [int(np.argmin(abs(eps - e))) for e in (0.05, 0.1, 0.2, 0.3)]
REPORT = {"elastic": [{"eps": float(eps[k]), "p_fe": float(p_fe[k]), "p_membrane": float(p_membrane[k]),
                       "p_thick": float(p_thick[k])} for k in pick]}
volumes = np.linspace(1.0, volume_ratio_at(0.6), 400)[1:]
REPORT["maximum"] = {"membrane_eq17": 4 / (3 * math.e) * H0 / R0,
                     "thick_sphere": float(max(hencky_sphere_pressure(v, [R_I, R_S], [1.0]) for v in volumes))}

# %% [markdown]
# ## Viscous: the membrane stress of the run against Eq. 22 along its eps(t)
#
# mu = 2/3 makes t_c = 1 t_i.

# %%
mu = 2.0 / 3.0
viscous_params = P.load("thick-sphere", [*common, f"blastocyst.mu_a={mu}", f"blastocyst.mu_b={mu}"])
viscous = run(viscous_params, OUT / "viscous", comm=comm, overwrite=True, progress=False).history
t = np.array([r["time"] for r in viscous])
eps_v = mid_strain([r["volume_ratio"] for r in viscous])
sigma_fe = membrane_stress([r["pressure"] for r in viscous], eps_v)
sigma_eq22 = viscous_membrane_along(t, eps_v, 1.0, mu)
pick = [int(np.argmin(abs(eps_v - e))) for e in (0.05, 0.1, 0.2, 0.3)]
REPORT["viscous"] = [{"time": float(t[k]), "eps": float(eps_v[k]), "sigma_fe": float(sigma_fe[k]),
                      "sigma_eq22": float(sigma_eq22[k])} for k in pick]

# %% [markdown]
# ## The tables

# %%
if comm.rank == 0:
    print("elastic thin shell (h0/R0 = %.4f):" % (H0 / R0))
    print(f"{'eps':>6s} {'p FE':>11s} {'p Eq.13':>11s} {'p Hencky':>11s} {'FE/Eq.13':>9s} {'FE/Hencky':>9s}")
    for r in REPORT["elastic"]:
        print(f"{r['eps']:6.3f} {r['p_fe']:11.5g} {r['p_membrane']:11.5g} {r['p_thick']:11.5g} "
              f"{r['p_fe'] / r['p_membrane']:9.4f} {r['p_fe'] / r['p_thick']:9.4f}")
    m = REPORT["maximum"]
    print(f"pressure maximum: Eq. 17 {m['membrane_eq17']:.5g}, thick-sphere integral {m['thick_sphere']:.5g} E")
    print(f"viscous thin shell (t_c = {1.5 * mu:g} t_i, pdot = {viscous_params.loading.pdot:g} E/t_i):")
    print(f"{'t':>7s} {'eps':>6s} {'sigma FE':>10s} {'sigma Eq.22':>11s} {'ratio':>7s}")
    for r in REPORT["viscous"]:
        print(f"{r['time']:7.2f} {r['eps']:6.3f} {r['sigma_fe']:10.5g} {r['sigma_eq22']:11.5g} "
              f"{r['sigma_fe'] / r['sigma_eq22']:7.4f}")

# %% [markdown]
# ## The picture: both comparisons side by side (drawn by rank 0)

# %%
if comm.rank == 0:
    from hatching_fenicsx.simulation.pictures import plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    left.plot(eps, p_fe, "k-", lw=2, label="finite elements (thick shell)")
    left.plot(eps, p_membrane, "--", label="membrane, Eq. 13")
    left.plot(eps, p_thick, ":", label="Hencky thick sphere")
    left.set_xlabel("mid-surface log strain eps")
    left.set_ylabel("pressure p / E")
    left.set_title(f"elastic, h0/R0 = {H0 / R0:.3f}")
    left.legend()
    left.grid(alpha=0.3)
    right.plot(t, sigma_fe, "k-", lw=2, label="p lambda^3 / (2 h0/R0) of the FE run")
    right.plot(t, sigma_eq22, "--", label="Eq. 22 along the run's eps(t)")
    right.set_xlabel("time t / t_i")
    right.set_ylabel("membrane stress sigma / E")
    right.set_title("viscous, t_c = 1 t_i")
    right.legend()
    right.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(OUT / "membrane.png", dpi=130)
    plt.close(fig)
    print(f"wrote {OUT}/membrane.png")
    show(OUT / "membrane.png")
comm.Barrier()  # the other ranks go on once rank 0 has written the picture
